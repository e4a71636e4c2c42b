"""The `registrar` node: LiDAR clouds in, verified loop closures out.

Threads: the cloud callback only queues each cloud into a bounded backlog (inputs.py, scan_intake.py) that a
scan thread of the node works off in order, thinning the waiting clouds evenly when odometry falls behind
(`scan.backlog`, `scan.backlog_mb`, counted). With KISS-ICP (no odometry topic) the scan thread only decodes and gives each cloud its odometry;
a mapping thread makes the keyframes, places and candidates from a backlog of
its own of the same bounds, which sheds the mapping of the oldest scans (`scans_unmapped`), never their odometry,
when it falls behind (LoopClosurePipeline.map_on_own_thread). Verification waits while clouds wait for either,
before a pair and between its encoding and its registration (`verification.yield_backlog`), and can yield the CPU
(`verification.niceness`). Odometry and timers each have a mutually exclusive callback
group, so under a MultiThreadedExecutor (main() uses one) odometry is never starved by a busy cloud stream.
The services answer on a DDS participant and executor of their
own (services.py), so a cheap request (an unknown id, a bad cloud) answers at once while clouds flood in
and a registration runs: registrations (and saves) run one at a time on the requests' own executor
threads, a few more wait, the rest are answered "busy". Candidates are
verified on a worker thread of the node, which also re-measures each new keyframe's odometry edge by ICP
before the next verification (pose_graph.odometry_edges), so the scan thread does not; what holds
Python's global lock for long (KISS-ICP, every registration of keyframe points: FPFH, RANSAC, ICP, and PREDATOR's
encodings and registrations) runs in child processes, so no thread of the node waits seconds for that lock. The verification queue is bounded: when full it drops by
`queue.drop_policy` (default: the oldest candidate of a revisit with a newer one waiting) and counts every drop.

Start-up relocalization (load_directory and relocalization.on_start; mapping/relocalization.py) runs on the
scan thread: map -> odom on /tf includes the offset of the odometry carried into the saved frame. What the
node counts of its inputs, and the warnings it gives once, are kept by mapping/scan_intake.py's InputBook.

Topics and services: see publishers.py and services.py; inputs: inputs.py; parameters: parameters.py and the
README.
"""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
import time

import rclpy
import rclpy.logging
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from predator_ros.mapping import LoopClosurePipeline, LoopEvent
from predator_ros.mapping.relocalization import Relocalization, StartUpRelocalization
from predator_ros.mapping.scan_intake import MB, InputBook, ScanBacklog
from predator_ros.mapping.verifiers import build_verification
from predator_ros.node_settings import NODE_NAMES
from predator_ros.registration import DEFAULT_WEIGHTS, WeightsNotFoundError
from predator_ros.registration.concurrency import process_cpu, yield_cpu
from predator_ros.registration.worker import RegistrationWorker
from predator_ros.ros.inputs import RegistrarInputs
from predator_ros.ros.parameters import RegistrarParameters
from predator_ros.ros.publishers import RegistrarPublishers
from predator_ros.ros.services import RegistrarServices

STOP_TIMEOUT_S = 1.5  # shutdown waits this long for the executor, then as long for the node's threads
SIGNAL_SETTLE_S = 0.2  # rclpy's signal thread is done with the executors' guard conditions by then
STOP_DEADLINE_S = 10.0  # a stop still under way after this is stuck: the node leaves, saying where
YIELD_POLL_S = 0.05  # how often verification, yielding to a backlog, looks again
EXECUTOR_THREADS = 4  # points, odometry, timers, parameter services (the node's services have their own)


class RegistrarNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__("registrar", **node_kwargs)
        try:
            self._setup()
        except BaseException as error:  # KeyboardInterrupt too: a SIGINT during the start
            if isinstance(error, KeyboardInterrupt):
                begin_stop()
            self.destroy_node()
            raise

    def _setup(self) -> None:
        self.parameters = RegistrarParameters(self, self._on_parameters_changed)
        s = self.parameters.settings
        self.verification = _verification(s)
        self.verification_worker = RegistrationWorker(
            s.method, s.weights, s.device, "registrar-verify", s.niceness, s.torch_threads
        )
        self.verification_worker.start()  # mapping verifies soon: its memory is there from the start, not mid-drive
        if s.load_directory or s.prior_map:
            self.pipeline = LoopClosurePipeline.load(
                s.load_directory or s.prior_map, config=self.parameters.mapping_config(), **self._pipeline_arguments()
            )
        else:
            self.pipeline = LoopClosurePipeline(self.parameters.mapping_config(), **self._pipeline_arguments())
        if s.prior_map:  # the saved map is session 0; this drive starts in an odometry frame of its own
            self.pipeline.start_session()
        scan = self.pipeline.config.scan
        self.intake = InputBook(*(ScanBacklog(scan.backlog, int(scan.backlog_mb * MB)) for _ in range(2)))
        if not s.odometry_topic:  # KISS-ICP's cost must not wait for mapping's (with a topic, odometry only buffers)
            self.pipeline.map_on_own_thread(self.intake.mapping)
        self.registration_worker = RegistrationWorker(s.method, s.weights, s.device)  # ~/register_clouds
        self.trajectory_changed = False  # keyframes or loops since the trajectory was last published
        self.outputs = RegistrarPublishers(self, self.pipeline)
        # ~/relocalize and the start-up
        on_start = bool(s.load_directory) and self.pipeline.config.relocalization.on_start
        self.relocalization = StartUpRelocalization(self.pipeline, on_start)

        stopping = threading.Event()
        self.inputs = RegistrarInputs(self, stopping)  # the subscriptions
        steady, timers = Clock(clock_type=ClockType.STEADY_TIME), MutuallyExclusiveCallbackGroup()
        self.create_timer(s.report_period_s, self.report, callback_group=timers, clock=steady)
        self.create_timer(s.publish_period_s, self._publish_trajectory, callback_group=timers, clock=steady)

        self._stopping = stopping
        self.threads_left: list[str] = []  # the threads still running when destroy_node stopped waiting
        self._worker = threading.Thread(target=self._verify_candidates, name="registrar-verify", daemon=True)
        self._scans = threading.Thread(target=self.inputs.process_scans, name="registrar-scans", daemon=True)
        self._mapping = threading.Thread(target=self.inputs.map_scans, name="registrar-mapping", daemon=True)
        self._worker.start()
        self._scans.start()
        if self.pipeline.maps_on_own_thread:
            self._mapping.start()
        self.service_handlers = RegistrarServices(self)  # answering from now on, on their own participant
        odometry = (
            f"odometry from {self.resolve_topic_name(s.odometry_topic)}"
            if s.odometry_topic
            else "odometry from KISS-ICP"
        )
        self.get_logger().info(
            f"listening on {self.resolve_topic_name('points')} ({s.reliability}, depth {s.depth}), {odometry}, "
            f"verification {s.method}, {self.pipeline.keyframes.next_id} keyframes loaded"
            + (
                f" from prior_map as session 0, this drive session {len(self.pipeline.session_starts) - 1}"
                if s.prior_map
                else ""
            )
        )

    def _pipeline_arguments(self) -> dict:
        """The verification's, with all its work in verification_worker's process, off this one's global lock
        and at its niceness: the global method's registrations (PREDATOR's encodings too, cached on the
        keyframes here), and the ICP from the prior (mapping/verifiers.py) of any global method."""
        arguments = self.verification.pipeline_arguments()
        worker = self.verification_worker
        if arguments["encoder"] is None:
            arguments["verifier"] = worker.keyframe_verifier()
        else:
            arguments["encoder"], arguments["verifier"] = worker.keyframe_encoder(), worker.encoded_keyframe_verifier()
        if arguments["prior_verifier"] is not None:
            arguments["prior_verifier"] = self.verification_worker.keyframe_verifier("icp")
        return arguments

    def relocalize(self, points) -> Relocalization:
        """Find a scan in the map with no prior (service or start-up); counted in ~/stats."""
        return self.relocalization.relocalize(points)

    def T_map_odom(self):
        """map_frame -> odom_frame: the pipeline's correction, and the offset of a relocalized session."""
        return self.pipeline.T_map_input_odom()

    # ---- verification (worker thread) and its outputs ---------------------------------------------------

    def _verify_candidates(self) -> None:
        yield_cpu(self.parameters.settings.niceness)  # on 2 cores, KISS-ICP may need the sensor's rate first
        while not self._stopping.is_set():
            if self._odometry_behind():  # the odometry's clouds first; candidates can wait
                self._stopping.wait(YIELD_POLL_S)
                continue
            try:
                for event in self.pipeline.verify_pending(max_items=1, timeout=0.2, pause=self._wait_for_odometry):
                    if self.context.ok():
                        self.on_loop_event(event)
            except Exception as error:  # noqa: BLE001 - keep verifying; one bad pair must not stop loop closure
                if self.context.ok() and not self._stopping.is_set():
                    self.get_logger().error(f"loop verification failed: {error!r}")

    def _odometry_behind(self) -> bool:
        return self.intake.behind(self.parameters.settings.yield_backlog)

    def _wait_for_odometry(self) -> None:
        """Between a verification's two halves (encoding, registration: each about a second of both cores on 64
        beams), until the odometry has caught up again."""
        while self._odometry_behind() and not self._stopping.is_set():
            self._stopping.wait(YIELD_POLL_S)

    def on_loop_event(self, event: LoopEvent):
        """Publish a verified pair (from the worker or a service); returns its LoopClosure message."""
        latency = self.intake.latency(event.source_id, event.target_id, time.perf_counter())
        if latency is not None:
            self.pipeline.stats.record_time("candidate_latency", latency)
        msg = self.outputs.event(event, self.inputs.base_frame)
        if event.accepted:
            self.trajectory_changed = True
            self.get_logger().info(f"loop {event.source_id} -> {event.target_id} {event.reason}")
        elif event.revoked:  # republished as rejected: the pose graph no longer uses it
            self.trajectory_changed = True
            self.get_logger().warning(f"loop {event.source_id} -> {event.target_id} {event.reason}")
        else:
            self.get_logger().debug(f"loop {event.source_id} -> {event.target_id} {event.reason}")
        return msg

    def _publish_trajectory(self) -> None:
        if self.trajectory_changed:
            self.trajectory_changed = False
            self.outputs.trajectory()
            self.outputs.markers()

    # ---- parameters, reports, shutdown ------------------------------------------------------------------

    def _on_parameters_changed(self, names: set[str]) -> None:
        if names - NODE_NAMES:
            self.pipeline.reconfigure(self.parameters.mapping_config())
            scan = self.pipeline.config.scan
            for backlog in (self.intake.backlog, self.intake.mapping):
                backlog.size, backlog.max_bytes = scan.backlog, int(scan.backlog_mb * MB)
            self.get_logger().info(f"applied {', '.join(sorted(names))}")

    def counts(self) -> dict:
        return {
            **self.intake.counts(),
            "queue_length": len(self.pipeline.queue),
            "cpu_s": process_cpu(),  # own and children's (KISS-ICP, verification): a replay measures a bag's cost
            "relocalization": self.relocalization.report,
            "sessions": list(self.pipeline.session_starts),
        }

    def summary(self) -> str:
        stats = self.pipeline.stats.as_dict()
        return self.intake.summary(self.pipeline.stats.progress(), stats["dropped"], stats["odometry_breaks"])

    def report(self) -> None:
        self.get_logger().info(self.summary())
        self.outputs.statistics(self.counts())

    def destroy_node(self) -> None:
        stopping = getattr(self, "_stopping", None)
        if stopping is not None:
            stopping.set()
            deadline = time.monotonic() + STOP_TIMEOUT_S  # a scan or pair in progress is abandoned after it
            threads = (self._scans, self._mapping, self._worker)
            for thread in threads:
                if thread.ident is not None:  # started
                    thread.join(timeout=max(0.0, deadline - time.monotonic()))
            self.threads_left = [thread.name for thread in threads if thread.is_alive()]
            self.pipeline.odometry.close()
            self.registration_worker.close()  # a request registering there gets its answer: failed
        if getattr(self, "verification_worker", None) is not None:  # started first thing in _setup
            self.verification_worker.close()
        services = getattr(self, "service_handlers", None)
        if services is not None:  # after the workers: no request still waits for one
            services.close()
        super().destroy_node()


def _verification(s):
    """The verification of the node's settings `s`; bad weights or methods as one ValueError line."""
    try:
        return build_verification(s.method, s.weights, s.device)
    except WeightsNotFoundError:
        raise ValueError(
            f"PREDATOR weights not found at {s.weights or DEFAULT_WEIGHTS}: pass a checkpoint with "
            "-p verification.weights:=<file.pt> (launchless_scripts/train.py makes one) or run "
            "another method: -p verification.method:=fpfh_ransac"
        ) from None
    except ValueError as error:  # e.g. damaged weights (model.CheckpointError): the file and why, one line
        raise ValueError(f"verification.method {s.method}: {error}") from None


def main(args=None) -> None:
    sys.setswitchinterval(0.001)  # threads take turns every 1 ms (not 5): a cheap request waits less
    try:
        rclpy.init(args=args)  # also installs SIGINT/SIGTERM handlers that shut the context down
    except _rclpy.RCLError as error:  # e.g. an argument rcl cannot parse ("-p name:=" with no value)
        raise SystemExit(f"registrar: {str(error).splitlines()[0]}") from None
    # Built before the node logs "listening": a SIGINT from then on (rclpy chains it to Python's
    # KeyboardInterrupt) must land inside the try below, not in the executor's constructor.
    executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS)
    try:
        node = RegistrarNode()
    except (ValueError, OSError, ImportError) as error:  # bad parameters, missing weights or state
        rclpy.try_shutdown()
        raise SystemExit(f"registrar: {error}") from None
    except KeyboardInterrupt:  # SIGINT as the start ends, e.g. right after "listening" was logged: a normal stop
        rclpy.try_shutdown()
        return
    try:
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        # A signal shut the context down between the executor's check and its next wait (an rclpy race):
        # a normal stop. Any other RCL failure, with the context still up, is real.
        if rclpy.ok():
            raise
    finally:
        begin_stop()
        # A signal has already shut the context down: log the totals only once the node (and with
        # it the /rosout publisher of its logger) is gone, to the console alone.
        summary = node.summary()
        executor.shutdown(timeout_sec=STOP_TIMEOUT_S)  # a registration request in progress is abandoned
        node.destroy_node()
        rclpy.logging.get_logger("registrar").info(summary)
        rclpy.try_shutdown()
        if node.threads_left:
            # A scan or pair still in native code (KISS-ICP, Open3D) when Python finalises can crash the
            # process (SIGSEGV, seen once under load): leave without finalising instead, as a normal stop.
            rclpy.logging.get_logger("registrar").info(f"stopped while {', '.join(node.threads_left)} still ran")
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)


def begin_stop() -> None:
    """Before the node's executors and threads stop: a watchdog, so that a stop still under way after STOP_DEADLINE_S
    leaves, saying where it was stuck; and a pause: rclpy's signal thread triggers every executor's guard condition from a
    list it reads without a lock, and an executor's shutdown destroys its own; one destroyed under the thread crashed
    the node (SIGSEGV in rcl_trigger_guard_condition, 1 stop in 10-20 under load, none in 40 with the pause)."""
    overdue = threading.Timer(STOP_DEADLINE_S, _leave, (f"the stop took over {STOP_DEADLINE_S:.0f} s",))
    overdue.daemon = True
    overdue.start()
    time.sleep(SIGNAL_SETTLE_S)


def _leave(reason: str) -> None:
    """Exit now, with every thread's stack on stderr: where a stop got stuck."""
    rclpy.logging.get_logger("registrar").error(f"{reason}: leaving now; the threads' stacks follow")
    faulthandler.dump_traceback(all_threads=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(1)


if __name__ == "__main__":
    main()
