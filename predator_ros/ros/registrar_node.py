"""The `registrar` node: LiDAR clouds in, verified loop closures out.

Threads: the cloud callback only queues each cloud into a bounded backlog (scan_intake.py) that a scan
thread of the node works off in order, shedding the oldest waiting cloud when odometry falls behind
(`scan.backlog`, `scan.backlog_mb`, counted); odometry and timers each have a mutually exclusive callback
group, so under a MultiThreadedExecutor (main() uses one) odometry is never starved by a busy cloud stream
(the pipeline serialises the two itself). The services answer on a DDS participant and executor of their
own (services.py), so a cheap request (an unknown id, a bad cloud) answers at once while clouds flood in
and a registration runs: registrations (and saves) run one at a time on the requests' own executor
threads, a few more wait, the rest are answered "busy". Candidates are
verified on a worker thread of the node, which also re-measures each new keyframe's odometry edge by ICP
before the next verification (pose_graph.odometry_edges), so the scan thread does not; what holds
Python's global lock for long (KISS-ICP, and every registration of keyframe points: FPFH, RANSAC, ICP)
runs in child processes, so no thread of the node waits seconds for that lock. The verification queue is bounded: when full it drops by
`queue.drop_policy` (default: the oldest candidate) and counts every drop. Stamps outside what a ROS
Time can carry on the outputs (STAMP_RANGE) are refused on arrival, counted.

Start-up relocalization (load_directory and relocalization.on_start; mapping/relocalization.py) runs on the
scan thread: map -> odom on /tf includes the offset of the odometry carried into the saved frame. What the
node counts of its inputs, and the warnings it gives once, are kept by mapping/scan_intake.py's InputBook.

Topics and services: see publishers.py and services.py; parameters: parameters.py and the README.
"""

from __future__ import annotations

import sys
import threading
import time

import rclpy
import rclpy.logging
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import PointCloud2

from predator_ros.mapping import LoopClosurePipeline, LoopEvent, ScanEvents
from predator_ros.mapping.relocalization import Relocalization, StartUpRelocalization
from predator_ros.mapping.scan_intake import DROP_HINTS, MB, STAMP_DROPS, InputBook, ScanBacklog
from predator_ros.mapping.verifiers import build_verification
from predator_ros.messages.decode import ConversionError, pose_to_matrix, scan_arrays, unused_time_field
from predator_ros.messages.stamps import stamp_problem, time_to_seconds
from predator_ros.node_settings import NODE_NAMES
from predator_ros.registration import DEFAULT_WEIGHTS, WeightsNotFoundError
from predator_ros.registration.worker import RegistrationWorker
from predator_ros.ros.parameters import RELIABILITY_POLICIES, RegistrarParameters
from predator_ros.ros.publishers import RegistrarPublishers
from predator_ros.ros.services import RegistrarServices

ODOMETRY_DEPTH = 100  # odometry comes faster than clouds, and waits while a cloud is processed
WARN_EVERY_S = 5.0  # throttle of repeated warnings (bad clouds, drops)
# Input stamps the node takes (s): scan + transform_tolerance (<= 10 s) must still fit a ROS Time (int32 s).
STAMP_RANGE = (0.0, 2.0**31 - 11.0)
STOP_TIMEOUT_S = 1.5  # shutdown waits this long for the executor, then as long for the node's threads
EXECUTOR_THREADS = 4  # points, odometry, timers, parameter services (the node's services have their own)


class RegistrarNode(Node):
    def __init__(self, **node_kwargs):
        super().__init__("registrar", **node_kwargs)
        try:
            self._setup()
        except BaseException:  # KeyboardInterrupt too: a SIGINT during the start
            self.destroy_node()
            raise

    def _setup(self) -> None:
        self.parameters = RegistrarParameters(self, self._on_parameters_changed)
        s = self.parameters.settings
        self.verification = _verification(s)
        self.verification_worker = RegistrationWorker(s.method, s.weights, s.device, "registrar-verify")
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
        self.intake = InputBook(ScanBacklog(scan.backlog, int(scan.backlog_mb * MB)))
        self.registration_worker = RegistrationWorker(s.method, s.weights, s.device)  # ~/register_clouds
        self.base_frame = s.base_frame
        self._trajectory_changed = False
        self.outputs = RegistrarPublishers(self, self.pipeline)
        # ~/relocalize and the start-up
        on_start = bool(s.load_directory) and self.pipeline.config.relocalization.on_start
        self.relocalization = StartUpRelocalization(self.pipeline, on_start)
        self.latest_scan = None  # points of the newest usable scan, for ~/relocalize use_latest_scan

        qos = QoSProfile(depth=s.depth, reliability=RELIABILITY_POLICIES[s.reliability])
        self.create_subscription(
            PointCloud2,
            "points",
            self._on_points,
            qos,
            callback_group=MutuallyExclusiveCallbackGroup(),
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self._on_bad_qos, message_lost=self._on_lost),
        )
        if s.odometry_topic:
            self.create_subscription(
                Odometry,
                s.odometry_topic,
                self.on_odometry,
                QoSProfile(depth=ODOMETRY_DEPTH, reliability=RELIABILITY_POLICIES[s.reliability]),
                callback_group=MutuallyExclusiveCallbackGroup(),
            )
        steady, timers = Clock(clock_type=ClockType.STEADY_TIME), MutuallyExclusiveCallbackGroup()
        self.create_timer(s.report_period_s, self.report, callback_group=timers, clock=steady)
        self.create_timer(s.publish_period_s, self._publish_trajectory, callback_group=timers, clock=steady)

        self._stopping = threading.Event()
        self._worker = threading.Thread(target=self._verify_candidates, name="registrar-verify", daemon=True)
        self._scans = threading.Thread(target=self._process_scans, name="registrar-scans", daemon=True)
        self._worker.start()
        self._scans.start()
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
        """The verification's, with every registration of keyframe points in verification_worker's process,
        off this one's global lock: the global method's unless it is PREDATOR's (encodings cached on the
        keyframes, registered here), and the ICP from the prior (mapping/verifiers.py) of any global method."""
        arguments = self.verification.pipeline_arguments()
        if arguments["encoder"] is None:
            arguments["verifier"] = self.verification_worker.keyframe_verifier()
        if arguments["prior_verifier"] is not None:
            arguments["prior_verifier"] = self.verification_worker.keyframe_verifier("icp")
        return arguments

    # ---- inputs (the cloud and the odometry callback groups) ---------------------------------------------

    def _on_points(self, msg: PointCloud2) -> None:
        self.intake.clouds_taken += 1
        stamp = self.stamp(msg.header, "a cloud", "bad_stamp")  # on arrival: counted even under overload
        if stamp is not None:
            self.intake.stream_gaps.add(stamp)
            self.intake.backlog.put((msg, stamp, time.perf_counter()), len(msg.data))

    def _on_lost(self, info) -> None:
        if not self.intake.lost(info.total_count):
            return
        self._warn_once(
            "lost",
            f"the middleware lost clouds on the way ({info.total_count} so far, counted in "
            "~/stats); reliability:=reliable avoids that",
        )

    def _process_scans(self) -> None:
        while not self._stopping.is_set():
            item = self.intake.backlog.get(timeout=0.2)
            if item is not None and self.context.ok():
                try:
                    self.process_cloud(*item)
                except Exception as error:  # noqa: BLE001 - one cloud must never stop the scan thread
                    self._reject("processing_failed", f"could not process a cloud: {error!r}")

    def stamp(self, header, what: str, reason: str) -> float | None:
        """The header stamp in seconds, or None (refused, counted) when it is no time or outputs could not
        carry it."""
        stamp = time_to_seconds(header.stamp)
        problem = stamp_problem(header.stamp)
        if not problem and STAMP_RANGE[0] <= stamp < STAMP_RANGE[1]:
            return stamp
        self._reject(
            reason,
            f"skipped {what} from frame '{header.frame_id}' stamped {header.stamp.sec} s "
            f"{header.stamp.nanosec} ns: " + (problem or f"stamps must lie in [0, {STAMP_RANGE[1]:.0f}) s"),
        )
        return None

    def process_cloud(self, msg: PointCloud2, stamp: float, received: float) -> None:
        """One cloud off the backlog (stamped on arrival by `stamp`, at perf_counter `received`): decoded,
        counted, relocalized at start-up, mapped."""
        time_field = self.pipeline.config.scan.time_field
        if unused := unused_time_field(msg, time_field):
            self._warn_once(
                "time_field",
                f"clouds carry per-point times (field '{unused}') and are used as they arrive: if the driver does "
                "not deskew them, set scan.time_field:=auto",
            )
        try:
            xyz, point_times = scan_arrays(msg, stamp, time_field)
        except ConversionError as error:
            self._reject("malformed", f"skipped a malformed cloud from frame '{msg.header.frame_id}': {error}")
            return
        if len(xyz) == 0:
            self._reject(
                "no_finite_points",
                f"skipped a cloud from frame '{msg.header.frame_id}' without a finite "
                f"point ({msg.width * msg.height} points)",
            )
            return
        self.intake.clouds_received += 1
        self.intake.points_received += len(xyz)
        self.latest_scan = xyz
        if not self.base_frame:
            self.base_frame = msg.header.frame_id
        elif msg.header.frame_id != self.base_frame:
            self._warn_once(
                f"frame:{msg.header.frame_id}",
                f"clouds arrive in frame '{msg.header.frame_id}' but "
                f"base_frame is '{self.base_frame}'; they are used as if in base_frame (no TF lookup)",
            )
        if not self.relocalization.admit(stamp, xyz, self._relocalization_note):
            return
        self._guarded(self.pipeline.process_scan, stamp, xyz, None, point_times)
        self.outputs.map_to_odom(stamp)
        self.pipeline.stats.record_time("scan_callback", time.perf_counter() - received)  # backlog wait included

    def _relocalization_note(self, level: str, message: str) -> None:
        if level == "not_relocalized":
            self._reject(level, message)
        else:
            getattr(self.get_logger(), level)(message)

    def relocalize(self, points) -> Relocalization:
        """Find a scan in the map with no prior (service or start-up); counted in ~/stats."""
        return self.relocalization.relocalize(points)

    def T_map_odom(self):
        """map_frame -> odom_frame: the pipeline's correction, and the offset of a relocalized session."""
        return self.pipeline.T_map_input_odom()

    def on_odometry(self, msg: Odometry) -> None:
        stamp = self.stamp(msg.header, "an odometry message", "bad_odometry")
        if stamp is None:
            return
        try:
            T_odom_base = pose_to_matrix(msg.pose.pose)
        except ConversionError as error:
            self._reject("bad_odometry", f"skipped an odometry message: {error}")
            return
        self.intake.odometry_received += 1
        odom_frame = self.parameters.settings.odom_frame
        if msg.header.frame_id != odom_frame:
            self._warn_once(
                "odom_frame",
                f"odometry is in frame '{msg.header.frame_id}' but odom_frame is "
                f"'{odom_frame}'; /tf and LoopClosure use '{odom_frame}'",
            )
        self._guarded(self.pipeline.add_odometry, stamp, T_odom_base)

    def _guarded(self, step, *args) -> None:
        """Run a pipeline step on an input; a failure (e.g. inside KISS-ICP) skips that input, counted."""
        try:
            self._handle(step(*args))
        except Exception as error:  # noqa: BLE001 - an exception here would stop the executor
            self._reject("processing_failed", f"could not process the input at {args[0]:.3f} s: {error!r}")

    def _handle(self, events: ScanEvents) -> None:
        """Log and count what a scan (or an odometry message releasing held scans) did."""
        log = self.get_logger()
        for stamp, reason in events.dropped:
            message = f"dropped the scan at {stamp:.3f} s: {reason}{DROP_HINTS.get(reason, '')}"
            if reason in STAMP_DROPS:
                count = self.pipeline.stats.dropped[reason]
                log.warning(f"{message} [{count} so far]", throttle_duration_sec=WARN_EVERY_S)
            else:
                self._warn_once(f"drop:{reason}", f"{message}; more are counted in ~/stats")
        if events.timeline_restart is not None:
            previous, first, session = events.timeline_restart
            log.warning(
                f"the scan stamps moved from {previous:.3f} s to {first:.3f} s and stayed there "
                f"({self.pipeline.config.scan.timeline_restart} scans in a row): took that as the new timeline; "
                f"mapping goes on in session {session}, a new odometry segment (timeline_restarts in ~/stats)"
            )
        self._trajectory_changed |= bool(events.keyframes)
        self.intake.queued(
            events.candidates, events.queue_dropped, time.perf_counter(), self.pipeline.config.queue.size
        )
        if events.queue_dropped:
            queue = self.pipeline.config.queue
            log.warning(
                f"verification is behind: the queue (queue.size={queue.size}) dropped "
                f"{len(events.queue_dropped)} candidates ({queue.drop_policy})",
                throttle_duration_sec=WARN_EVERY_S,
            )
        for eviction in events.evictions:
            self._warn_once(
                f"evict:{eviction.what}",
                f"memory bound reached: from now on the {eviction.what} of the "
                f"oldest keyframes is dropped (first: keyframe {eviction.keyframe_id}; see keyframe.max_*)",
            )

    def _reject(self, reason: str, message: str) -> None:
        count = self.intake.reject(reason)
        self.get_logger().warning(f"{message} [{count} {reason} so far]", throttle_duration_sec=WARN_EVERY_S)

    def _warn_once(self, key: str, message: str) -> None:
        if self.intake.first(key):
            self.get_logger().warning(message)

    def _on_bad_qos(self, event) -> None:
        policy = event.last_policy_kind.name.removeprefix("RMW_QOS_POLICY_")
        hint = "; try reliability:=best_effort" if policy == "RELIABILITY" else ""
        self.get_logger().warning(
            f"a publisher on {self.resolve_topic_name('points')} has incompatible QoS (policy {policy}){hint}"
        )

    # ---- verification (worker thread) and its outputs ---------------------------------------------------

    def _verify_candidates(self) -> None:
        while not self._stopping.is_set():
            try:
                for event in self.pipeline.verify_pending(max_items=1, timeout=0.2):
                    if self.context.ok():
                        self.on_loop_event(event)
            except Exception as error:  # noqa: BLE001 - keep verifying; one bad pair must not stop loop closure
                if self.context.ok() and not self._stopping.is_set():
                    self.get_logger().error(f"loop verification failed: {error!r}")

    def on_loop_event(self, event: LoopEvent):
        """Publish a verified pair (from the worker or a service); returns its LoopClosure message."""
        latency = self.intake.latency(event.source_id, event.target_id, time.perf_counter())
        if latency is not None:
            self.pipeline.stats.record_time("candidate_latency", latency)
        msg = self.outputs.event(event, self.base_frame)
        if event.accepted:
            self._trajectory_changed = True
            self.get_logger().info(f"loop {event.source_id} -> {event.target_id} {event.reason}")
        elif event.revoked:  # republished as rejected: the pose graph no longer uses it
            self._trajectory_changed = True
            self.get_logger().warning(f"loop {event.source_id} -> {event.target_id} {event.reason}")
        else:
            self.get_logger().debug(f"loop {event.source_id} -> {event.target_id} {event.reason}")
        return msg

    def _publish_trajectory(self) -> None:
        if self._trajectory_changed:
            self._trajectory_changed = False
            self.outputs.trajectory()
            self.outputs.markers()

    # ---- parameters, reports, shutdown ------------------------------------------------------------------

    def _on_parameters_changed(self, names: set[str]) -> None:
        if names - NODE_NAMES:
            self.pipeline.reconfigure(self.parameters.mapping_config())
            scan = self.pipeline.config.scan
            self.intake.backlog.size, self.intake.backlog.max_bytes = scan.backlog, int(scan.backlog_mb * MB)
            self.get_logger().info(f"applied {', '.join(sorted(names))}")

    def counts(self) -> dict:
        return {
            **self.intake.counts(),
            "queue_length": len(self.pipeline.queue),
            "relocalization": self.relocalization.report,
            "sessions": list(self.pipeline.session_starts),
        }

    def summary(self) -> str:
        return self.intake.summary(self.pipeline.stats.progress(), self.pipeline.stats.as_dict()["dropped"])

    def report(self) -> None:
        self.get_logger().info(self.summary())
        self.outputs.statistics(self.counts())

    def destroy_node(self) -> None:
        stopping = getattr(self, "_stopping", None)
        if stopping is not None:
            stopping.set()
            deadline = time.monotonic() + STOP_TIMEOUT_S  # a scan or pair in progress is abandoned after it
            for thread in (self._scans, self._worker):
                thread.join(timeout=max(0.0, deadline - time.monotonic()))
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
        # A signal has already shut the context down: log the totals only once the node (and with
        # it the /rosout publisher of its logger) is gone, to the console alone.
        summary = node.summary()
        executor.shutdown(timeout_sec=STOP_TIMEOUT_S)  # a registration request in progress is abandoned
        node.destroy_node()
        rclpy.logging.get_logger("registrar").info(summary)
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
