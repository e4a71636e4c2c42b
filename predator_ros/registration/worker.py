"""Registration of arbitrary cloud pairs (the ~/register_clouds service) in a child process.

Open3D's FPFH and RANSAC hold Python's global lock for up to seconds per call; run in the node, one
request would stall its scan thread, its other services and its shutdown for that long. In a child
process (its own registrar of the node's method, built on the first request) the node's threads keep
running while the request's executor thread waits on the pipe.
"""

from __future__ import annotations

import multiprocessing
import threading

import numpy as np

STOP_TIMEOUT_S = 1.0  # then a registration in progress is killed


class RegistrationWorker:
    def __init__(self, method: str, weights: str, device: str):
        self._arguments = (method, weights, device)
        self._lock = threading.Lock()  # one request at a time on the pipe
        self._pipe = self._process = None

    def register(self, source: np.ndarray, target: np.ndarray, init: np.ndarray | None = None):
        """RegistrationResult of the node's method; raises what the registrar raised (e.g. ValueError)."""
        with self._lock:
            if self._process is None:
                context = multiprocessing.get_context("spawn")  # no fork of a process with middleware threads
                self._pipe, child = context.Pipe()
                self._process = context.Process(target=_serve, args=(*self._arguments, child), daemon=True,
                                                 name="registrar-requests")
                self._process.start()
                child.close()
            self._pipe.send((source, target, init))
            outcome = self._pipe.recv()
        if isinstance(outcome, Exception):
            raise outcome
        return outcome

    def close(self) -> None:
        if self._process is not None:
            self._pipe.close()  # the child sees the end of its input and exits
            self._process.join(STOP_TIMEOUT_S)
            if self._process.is_alive():
                self._process.kill()


def _serve(method: str, weights: str, device: str, pipe) -> None:
    import signal

    from predator_ros.mapping.verifiers import build_verification

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it closes the pipe
    registration = build_verification(method, weights, device).registration
    while True:
        try:
            source, target, init = pipe.recv()
        except (EOFError, OSError):
            return
        try:
            outcome = registration.register(source, target, init=init)
        except Exception as error:  # noqa: BLE001 - handed to the parent, which answers with it
            # Plain types: any exception class may not survive the pipe, these two always do.
            outcome = ValueError(str(error)) if isinstance(error, ValueError) else \
                RuntimeError(f"{type(error).__name__}: {error}")
        pipe.send(outcome)
