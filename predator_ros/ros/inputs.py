"""The registrar's inputs: the cloud and odometry subscriptions, the scan thread that works off the backlog, and
the mapping thread after it.

The cloud callback only stamps each cloud and puts it into the bounded backlog (mapping/scan_intake.py), so DDS
is always read at once; the scan thread decodes, relocalizes at start-up (mapping/relocalization.py) and gives it
its odometry; the mapping thread maps it (keyframe, place, candidates). Odometry has a mutually exclusive callback group of its own, so a busy cloud stream never starves it (the
pipeline serialises the two itself). Stamps outside what a ROS Time can carry on the outputs (STAMP_RANGE)
are refused on arrival; every input not used is counted by reason in the node's InputBook, and logged
(throttled, or once per kind).
"""

from __future__ import annotations

import threading
import time

from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import QoSProfile
from sensor_msgs.msg import PointCloud2

from predator_ros.mapping import ScanEvents
from predator_ros.messages.decode import ConversionError, pose_to_matrix, scan_arrays, unused_time_field
from predator_ros.messages.stamps import input_stamp
from predator_ros.ros.parameters import RELIABILITY_POLICIES

ODOMETRY_DEPTH = 100  # odometry comes faster than clouds, and waits while a cloud is processed
WARN_EVERY_S = 5.0  # throttle of repeated warnings (bad clouds, drops)


class RegistrarInputs:
    def __init__(self, node, stopping: threading.Event):
        """Subscribes `node` (a RegistrarNode) to its inputs; `process_scans` runs its scan thread until
        `stopping` is set."""
        self.node, self.stopping = node, stopping
        self.pipeline, self.intake, self.log = node.pipeline, node.intake, node.get_logger()
        s = node.parameters.settings
        self.base_frame = s.base_frame  # the clouds' frame, from the first cloud unless set
        self.latest_scan = None  # points of the newest usable scan, for ~/relocalize use_latest_scan
        node.create_subscription(
            PointCloud2,
            "points",
            self.on_points,
            QoSProfile(depth=s.depth, reliability=RELIABILITY_POLICIES[s.reliability]),
            callback_group=MutuallyExclusiveCallbackGroup(),
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self.on_bad_qos, message_lost=self.on_lost),
        )
        if s.odometry_topic:
            node.create_subscription(
                Odometry,
                s.odometry_topic,
                self.on_odometry,
                QoSProfile(depth=ODOMETRY_DEPTH, reliability=RELIABILITY_POLICIES[s.reliability]),
                callback_group=MutuallyExclusiveCallbackGroup(),
            )

    def on_points(self, msg: PointCloud2) -> None:
        self.intake.clouds_taken += 1
        stamp = self.stamp(msg.header, "a cloud", "bad_stamp")  # on arrival: counted even under overload
        if stamp is not None:
            self.intake.stream_gaps.add(stamp)
            self.intake.backlog.put((msg, stamp, time.perf_counter()), len(msg.data))

    def on_lost(self, info) -> None:
        if self.intake.lost(info.total_count):
            self.warn_once(
                "lost",
                f"the middleware lost clouds on the way ({info.total_count} so far, counted in "
                "~/stats); reliability:=reliable avoids that",
            )

    def on_bad_qos(self, event) -> None:
        policy = event.last_policy_kind.name.removeprefix("RMW_QOS_POLICY_")
        hint = "; try reliability:=best_effort" if policy == "RELIABILITY" else ""
        self.log.warning(
            f"a publisher on {self.node.resolve_topic_name('points')} has incompatible QoS (policy {policy}){hint}"
        )

    def process_scans(self) -> None:
        """The scan thread: the backlog's clouds, in order."""
        while not self.stopping.is_set():
            item = self.intake.backlog.get(timeout=0.2)
            if item is not None and self.node.context.ok():
                try:
                    self.process_cloud(*item)
                except Exception as error:  # noqa: BLE001 - one cloud must never stop the scan thread
                    self.reject("processing_failed", f"could not process a cloud: {error!r}")

    def map_scans(self) -> None:
        """The mapping thread: keyframes, places and candidates of the scans the scan thread gave odometry, in order."""
        while not self.stopping.is_set():
            try:
                events = self.pipeline.map_next(timeout=0.2)
                if events is not None and self.node.context.ok():
                    self._handle(events)
            except Exception as error:  # noqa: BLE001 - one scan must never stop the mapping thread
                self.reject("processing_failed", f"could not map a scan: {error!r}")

    def stamp(self, header, what: str, reason: str) -> float | None:
        """The header stamp in seconds, or None (refused, counted) when it is no time or outputs could not
        carry it."""
        stamp, problem = input_stamp(header.stamp)
        if not problem:
            return stamp
        self.reject(
            reason,
            f"skipped {what} from frame '{header.frame_id}' stamped {header.stamp.sec} s "
            f"{header.stamp.nanosec} ns: {problem}",
        )
        return None

    def process_cloud(self, msg: PointCloud2, stamp: float, received: float) -> None:
        """One cloud off the backlog (stamped on arrival by `stamp`, at perf_counter `received`): decoded,
        counted, relocalized at start-up, mapped."""
        time_field, frame = self.pipeline.config.scan.time_field, msg.header.frame_id
        if unused := unused_time_field(msg, time_field):
            self.warn_once(
                "time_field",
                f"clouds carry per-point times (field '{unused}') and are used as they arrive: if the driver does "
                "not deskew them, set scan.time_field:=auto",
            )
        try:
            xyz, point_times = scan_arrays(msg, stamp, time_field)
        except ConversionError as error:
            return self.reject("malformed", f"skipped a malformed cloud from frame '{frame}': {error}")
        if len(xyz) == 0:
            return self.reject(
                "no_finite_points",
                f"skipped a cloud from frame '{frame}' without a finite point ({msg.width * msg.height} points)",
            )
        self.intake.clouds_received += 1
        self.intake.points_received += len(xyz)
        self.latest_scan = xyz
        if not self.base_frame:
            self.base_frame = frame
        elif frame != self.base_frame:
            self.warn_once(
                f"frame:{frame}",
                f"clouds arrive in frame '{frame}' but base_frame is '{self.base_frame}'; they are used as if in "
                "base_frame (no TF lookup)",
            )
        if not self.node.relocalization.admit(stamp, xyz, self._relocalization_note):
            return
        self._guarded(self.pipeline.process_scan, stamp, xyz, None, point_times)
        self.node.outputs.map_to_odom(stamp)
        self.pipeline.stats.record_time("scan_callback", time.perf_counter() - received)  # backlog wait included

    def on_odometry(self, msg: Odometry) -> None:
        stamp = self.stamp(msg.header, "an odometry message", "bad_odometry")
        if stamp is None:
            return
        try:
            T_odom_base = pose_to_matrix(msg.pose.pose)
        except ConversionError as error:
            return self.reject("bad_odometry", f"skipped an odometry message: {error}")
        self.intake.odometry_received += 1
        odom_frame = self.node.parameters.settings.odom_frame
        if msg.header.frame_id != odom_frame:
            self.warn_once(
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
            self.reject("processing_failed", f"could not process the input at {args[0]:.3f} s: {error!r}")

    def _handle(self, events: ScanEvents) -> None:
        """Log and count what a scan (or an odometry message releasing held scans) did."""
        config = self.pipeline.config
        self.node.trajectory_changed |= bool(events.keyframes)
        self.intake.queued(events.candidates, events.queue_dropped, time.perf_counter(), config.queue.size)
        stats = self.pipeline.stats
        for how, key, message in self.intake.notes(events, stats.dropped, config, stats.odometry_breaks):
            if how == "once":
                self.warn_once(key, message)
            elif how == "warning":
                self.log.warning(message)
            elif key == "queue":  # throttled apart from the stamp drops: one must not hide the other
                self.log.warning(message, throttle_duration_sec=WARN_EVERY_S)
            elif key == "odometry_break":  # apart too: a lost track must not hide behind a queue warning
                self.log.warning(message, throttle_duration_sec=WARN_EVERY_S)
            else:
                self.log.warning(message, throttle_duration_sec=WARN_EVERY_S)

    def _relocalization_note(self, level: str, message: str) -> None:
        if level == "not_relocalized":
            self.reject(level, message)
        else:
            getattr(self.log, level)(message)

    def reject(self, reason: str, message: str) -> None:
        count = self.intake.reject(reason)
        self.log.warning(f"{message} [{count} {reason} so far]", throttle_duration_sec=WARN_EVERY_S)

    def warn_once(self, key: str, message: str) -> None:
        if self.intake.first(key):
            self.log.warning(message)
