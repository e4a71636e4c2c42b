"""Registration of cloud pairs in a child process: the ~/register_clouds service, and the node's loop
verification: any method's registration of the keyframes' points, and PREDATOR's encoding of a keyframe and
registration of two encodings (the encodings travel back and forth, cached on the node's keyframes).

Open3D's FPFH, RANSAC and ICP hold Python's global lock for up to seconds per call; run in the node, one
registration would stall its scan thread, its other services and its shutdown for that long (measured
under a 50 Hz flood: 0.5-0.9 s stalls of every other thread while a loop was verified by FPFH), and
PREDATOR's network is many small torch calls, each taking the lock, which a niced thread of the node would
still take from the scan thread. In a child process (its own registration per method, built on the first
request of that method) the node's threads keep running while the caller waits on the pipe, and a niced
child on few torch threads leaves the cores to them.
"""

from __future__ import annotations

import multiprocessing
import threading

import numpy as np

from predator_ros.registration import build
from predator_ros.registration.concurrency import yield_cpu

STOP_TIMEOUT_S = 1.0  # then a registration in progress is killed


class RegistrationWorker:
    def __init__(
        self,
        method: str,
        weights: str,
        device: str,
        name: str = "registrar-requests",
        niceness: int = 0,
        torch_threads: int = 0,
    ):
        """`method`: what register() uses unless told another; `weights`, `device`: PREDATOR's; `niceness`: how far
        the child yields the CPU to its parent's other work (concurrency.yield_cpu); `torch_threads`: PREDATOR's
        torch threads there (0: torch's default, one per core)."""
        self.method, self.name = method, name
        self._arguments = (weights, device, niceness, torch_threads)
        self._lock = threading.Lock()  # one request at a time on the pipe
        self._pipe = self._process = None

    @property
    def pid(self) -> int | None:
        """The child's process id, once the first request started it."""
        return self._process.pid if self._process is not None else None

    def register(
        self,
        source: np.ndarray,
        target: np.ndarray,
        init_T_target_source: np.ndarray | None = None,
        method: str | None = None,
    ):
        """RegistrationResult of `method` (default: the worker's); raises what the registration raised
        (e.g. ValueError)."""
        return self._request("register", method or self.method, source, target, init_T_target_source)

    def encode(self, points: np.ndarray):
        """PREDATOR's encoding of a cloud (PredatorRegistration.encode), for register_encoded."""
        return self._request("encode", "predator", points)

    def register_encoded(self, encoded_source, encoded_target, init_T_target_source: np.ndarray | None = None):
        """PREDATOR's RegistrationResult of two encodings (PredatorRegistration.register_encoded)."""
        return self._request("register_encoded", "predator", encoded_source, encoded_target, init_T_target_source)

    def _request(self, operation: str, method: str, *arguments):
        with self._lock:
            self._start()
            self._pipe.send((operation, method, arguments))
            outcome = self._pipe.recv()
        if isinstance(outcome, Exception):
            raise outcome
        return outcome

    def start(self) -> None:
        """Start the child now rather than on the first request (which then waits for no start-up)."""
        with self._lock:
            self._start()

    def _start(self) -> None:
        if self._process is None:
            context = multiprocessing.get_context("spawn")  # no fork of a process with middleware threads
            self._pipe, child = context.Pipe()
            self._process = context.Process(target=_serve, args=(*self._arguments, child), daemon=True, name=self.name)
            self._process.start()
            child.close()

    def keyframe_verifier(self, method: str | None = None):
        """A pipeline Verifier (source keyframe, target keyframe, init_T_target_source) -> result that registers
        the two keyframes' points here, as mapping.verifiers does in-process."""
        return lambda source, target, init_T_target_source: self.register(
            source.points, target.points, init_T_target_source, method
        )

    def keyframe_encoder(self):
        """A pipeline Encoder (keyframe -> encoding) that encodes here, as mapping.verifiers' PREDATOR does."""
        return lambda keyframe: self.encode(keyframe.points)

    def encoded_keyframe_verifier(self):
        """A pipeline Verifier that registers the two keyframes' cached encodings here."""
        return lambda source, target, init_T_target_source: self.register_encoded(
            source.encoding, target.encoding, init_T_target_source
        )

    def close(self) -> None:
        if self._process is not None:
            self._pipe.close()  # the child sees the end of its input and exits
            self._process.join(STOP_TIMEOUT_S)
            if self._process.is_alive():
                self._process.kill()


def _serve(weights: str, device: str, niceness: int, torch_threads: int, pipe) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it closes the pipe
    yield_cpu(niceness)
    registrations = {}  # method -> its registration, built on its first request
    while True:
        try:
            operation, method, arguments = pipe.recv()
        except (EOFError, OSError):
            return
        try:
            if method not in registrations:
                registrations[method] = build(method, weights, device)
                if method == "predator" and torch_threads:
                    import torch

                    torch.set_num_threads(torch_threads)
            outcome = getattr(registrations[method], operation)(*arguments)
        except Exception as error:  # noqa: BLE001 - handed to the parent, which answers with it
            # Plain types: any exception class may not survive the pipe, these two always do.
            outcome = (
                ValueError(str(error))
                if isinstance(error, ValueError)
                else RuntimeError(f"{type(error).__name__}: {error}")
            )
        pipe.send(outcome)
