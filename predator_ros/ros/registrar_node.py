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

Start-up relocalization (load_directory and relocalization.on_start): the scan thread finds each new scan
in the loaded map, with no prior, until one is found (or relocalization.start_attempts are spent); only
then does mapping go on, with the new odometry carried into the saved frame (ContinuedOdometry), so the
robot continues in the old map frame and map -> odom on /tf includes the offset. Scans before are not mapped.

Topics and services: see publishers.py and services.py; parameters: parameters.py and the README.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import Counter, OrderedDict

import numpy as np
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

from predator_ros.geometry.transforms import invert
from predator_ros.mapping import LoopClosurePipeline, LoopEvent, ScanEvents
from predator_ros.mapping.relocalization import ContinuedOdometry, Relocalization, Relocalizer
from predator_ros.mapping.scan_intake import ScanBacklog, StreamGaps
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
MB = 2**20
STAMP_DROPS = ("stamp_not_increasing", "stamp_jump")
EXECUTOR_THREADS = 4  # points, odometry, timers, parameter services (the node's services have their own)
_DROP_HINTS = {
    "no_odometry": " (see odometry.hold_time)",
    "odometry_gap": " (see odometry.max_stamp_gap)",
    "stamp_not_increasing": ": its stamp is not after the previous scan's",
    "stamp_jump": " (its stamp is more than scan.max_stamp_jump after the previous scan's)",
    "odometry_no_fit": ": it fits the previous scans nowhere (not a LiDAR scan of this place?)",
    "too_few_points": " (see scan.min_points)",
    "degenerate_extent": " (see scan.min_extent)",
}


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
        try:
            self.verification = build_verification(s.method, s.weights, s.device)
        except WeightsNotFoundError:
            raise ValueError(
                f"PREDATOR weights not found at {s.weights or DEFAULT_WEIGHTS}: pass a checkpoint with "
                "-p verification.weights:=<file.pt> (launchless_scripts/train.py makes one) or run "
                "another method: -p verification.method:=fpfh_ransac"
            ) from None
        except ValueError as error:  # e.g. damaged weights (model.CheckpointError): the file and why, one line
            raise ValueError(f"verification.method {s.method}: {error}") from None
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
        self.clouds_received = self.points_received = self.odometry_received = 0
        self.clouds_taken = self.messages_lost = 0  # from DDS; what the middleware reported lost
        scan = self.pipeline.config.scan
        self.backlog, self.stream_gaps = ScanBacklog(scan.backlog, int(scan.backlog_mb * MB)), StreamGaps()
        self.registration_worker = RegistrationWorker(s.method, s.weights, s.device)  # ~/register_clouds
        self.rejected: Counter[str] = Counter()  # inputs not used, by reason
        self.base_frame = s.base_frame
        self._warned: set[str] = set()
        self._queued_at: OrderedDict[tuple[int, int], float] = OrderedDict()  # candidate -> enqueue time
        self._queued_lock = threading.Lock()  # the scan callback adds, the worker and services take
        self._trajectory_changed = False
        self.outputs = RegistrarPublishers(self, self.pipeline)
        self.relocalizer = Relocalizer(self.pipeline)  # ~/relocalize and start-up; indexes the map on first use
        self.latest_scan = None  # points of the newest usable scan, for ~/relocalize use_latest_scan
        self._relocalizing = bool(s.load_directory) and self.pipeline.config.relocalization.on_start
        self.relocalization = {
            "on_start": "pending" if self._relocalizing else "off",
            "start_attempts": 0,
            "start_keyframe_id": None,
            "start_T_map_base": None,
            "requests": 0,
            "found": 0,
        }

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
                self._on_odometry,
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
        self._service_handlers = RegistrarServices(self)  # answering from now on, on their own participant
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
        self.clouds_taken += 1
        stamp = self._stamp(msg.header, "a cloud", "bad_stamp")  # on arrival: counted even under overload
        if stamp is not None:
            self.stream_gaps.add(stamp)
            self.backlog.put((msg, stamp, time.perf_counter()), len(msg.data))

    def _on_lost(self, info) -> None:
        if info.total_count >= 2**31:  # Fast DDS (Kilted wheels) was seen reporting 2^64 - 2^31 and the like
            return
        self.messages_lost = max(self.messages_lost, int(info.total_count))
        self._warn_once(
            "lost",
            f"the middleware lost clouds on the way ({info.total_count} so far, counted in "
            "~/stats); reliability:=reliable avoids that",
        )

    def _process_scans(self) -> None:
        while not self._stopping.is_set():
            item = self.backlog.get(timeout=0.2)
            if item is not None and self.context.ok():
                try:
                    self._process_cloud(*item)
                except Exception as error:  # noqa: BLE001 - one cloud must never stop the scan thread
                    self._reject("processing_failed", f"could not process a cloud: {error!r}")

    def _stamp(self, header, what: str, reason: str) -> float | None:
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

    def _process_cloud(self, msg: PointCloud2, stamp: float, received: float) -> None:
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
        self.clouds_received += 1
        self.points_received += len(xyz)
        self.latest_scan = xyz
        if not self.base_frame:
            self.base_frame = msg.header.frame_id
        elif msg.header.frame_id != self.base_frame:
            self._warn_once(
                f"frame:{msg.header.frame_id}",
                f"clouds arrive in frame '{msg.header.frame_id}' but "
                f"base_frame is '{self.base_frame}'; they are used as if in base_frame (no TF lookup)",
            )
        self._relocalize_again_if_lost()
        if self._relocalizing and not self._relocalized_at_start(stamp, xyz):
            return
        self._guarded(self.pipeline.process_scan, stamp, xyz, None, point_times)
        self.outputs.map_to_odom(stamp)
        self.pipeline.stats.record_time("scan_callback", time.perf_counter() - received)  # backlog wait included

    def relocalize(self, points) -> Relocalization:
        """Find a scan in the map with no prior (service or start-up); counted in ~/stats."""
        found = self.relocalizer(points)
        self.relocalization["requests"] += 1
        self.relocalization["found"] += found.found
        return found

    def _relocalized_at_start(self, stamp: float, xyz) -> bool:
        """Start-up: True once mapping may go on with this scan (found in the map, or attempts spent)."""
        report, attempts = self.relocalization, self.pipeline.config.relocalization.start_attempts
        report["start_attempts"] += 1
        found = self.relocalize(xyz)
        log = self.get_logger()
        if found.found:
            T_saved_odom_base = invert(self.pipeline.T_map_odom()) @ found.T_map_base
            with self.pipeline._scan_lock:  # odometry must not be released half-carried
                self.pipeline.odometry = ContinuedOdometry(self.pipeline.odometry, stamp, T_saved_odom_base)
            self._relocalizing = False
            report.update(
                on_start="found",
                start_keyframe_id=found.keyframe_id,
                start_T_map_base=np.round(found.T_map_base, 4).tolist(),
            )
            x, y, z = found.T_map_base[:3, 3]
            log.info(
                f"relocalized the scan at {stamp:.3f} s in the loaded map at ({x:.2f}, {y:.2f}, {z:.2f}) m, "
                f"at keyframe {found.keyframe_id} (attempt {report['start_attempts']}): {found.reason}; "
                "mapping continues in the saved map frame"
            )
            return True
        if report["start_attempts"] >= attempts:
            self._relocalizing = False
            report["on_start"] = "not_found"
            log.warning(
                f"start-up relocalization gave up after {attempts} scans ({found.reason}); mapping goes "
                "on unrelocalized, in the saved odometry frame"
            )
            return True
        self._reject(
            "not_relocalized",
            f"the scan at {stamp:.3f} s is not mapped: {found.reason} "
            f"(start-up relocalization, attempt {report['start_attempts']} of {attempts})",
        )
        return False

    def _relocalize_again_if_lost(self) -> None:
        odometry = self.pipeline.odometry
        if isinstance(odometry, ContinuedOdometry) and odometry.lost:  # its relocalized scan got no odometry
            with self.pipeline._scan_lock:
                self.pipeline.odometry = odometry.source
            self._relocalizing, self.relocalization["on_start"] = True, "pending"
            self.get_logger().warning("the relocalized scan got no odometry: relocalizing again")

    def T_map_odom(self):
        """map_frame -> odom_frame: the pipeline's correction, and the offset of a relocalized session."""
        offset = getattr(self.pipeline.odometry, "T_saved_odom_odom", None)
        return self.pipeline.T_map_odom() if offset is None else self.pipeline.T_map_odom() @ offset

    def _on_odometry(self, msg: Odometry) -> None:
        stamp = self._stamp(msg.header, "an odometry message", "bad_odometry")
        if stamp is None:
            return
        try:
            T_odom_base = pose_to_matrix(msg.pose.pose)
        except ConversionError as error:
            self._reject("bad_odometry", f"skipped an odometry message: {error}")
            return
        self.odometry_received += 1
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
            message = f"dropped the scan at {stamp:.3f} s: {reason}{_DROP_HINTS.get(reason, '')}"
            if reason in STAMP_DROPS:  # rare and telling: each is logged (throttled), with the count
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
        now = time.perf_counter()
        with self._queued_lock:
            for candidate in events.candidates:
                self._queued_at[(candidate.source_id, candidate.target_id)] = now
            for candidate in events.queue_dropped:
                self._queued_at.pop((candidate.source_id, candidate.target_id), None)
            while len(self._queued_at) > 4 * self.pipeline.config.queue.size:  # skipped ones never come back
                self._queued_at.popitem(last=False)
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
        self.rejected[reason] += 1
        self.get_logger().warning(
            f"{message} [{self.rejected[reason]} {reason} so far]", throttle_duration_sec=WARN_EVERY_S
        )

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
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
        with self._queued_lock:
            queued = self._queued_at.pop((event.source_id, event.target_id), None)
        if queued is not None:
            self.pipeline.stats.record_time("candidate_latency", time.perf_counter() - queued)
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
            self.backlog.size, self.backlog.max_bytes = scan.backlog, int(scan.backlog_mb * MB)
            self.get_logger().info(f"applied {', '.join(sorted(names))}")

    def counts(self) -> dict:
        return {
            "clouds_taken": self.clouds_taken,
            "clouds_shed": self.backlog.shed,
            "clouds_lost_reported": self.messages_lost,
            "clouds_missing_by_stamp": self.stream_gaps.missing,
            "clouds_received": self.clouds_received,
            "points_received": self.points_received,
            "odometry_received": self.odometry_received,
            "rejected_inputs": dict(self.rejected),
            "backlog_length": len(self.backlog),
            "backlog_mb": round(self.backlog.bytes / MB, 1),
            "queue_length": len(self.pipeline.queue),
            "relocalization": self.relocalization,
            "sessions": list(self.pipeline.session_starts),
        }

    @property
    def clouds_rejected(self) -> int:
        return self.rejected["malformed"] + self.rejected["no_finite_points"] + self.rejected["bad_stamp"]

    def summary(self) -> str:
        progress = self.pipeline.stats.progress()
        dropped = self.pipeline.stats.as_dict()["dropped"]
        text = (
            f"received {self.clouds_received} clouds ({self.points_received} finite points), skipped "
            f"{self.clouds_rejected} unusable, shed {self.backlog.shed}; {progress['keyframes']} keyframes, "
            f"{progress['candidates']} "
            f"candidates, {progress['verified']} verified, {progress['accepted']} accepted"
        )
        return text + (f"; dropped {dict(dropped)}" if dropped else "")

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
        services = getattr(self, "_service_handlers", None)
        if services is not None:  # after the workers: no request still waits for one
            services.close()
        super().destroy_node()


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
