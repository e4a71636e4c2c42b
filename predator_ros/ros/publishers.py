"""The registrar's outputs: one publisher per topic, fed from the pipeline's events and state.

Topics (private ones under the node name, e.g. /registrar/loop_closures):
  ~/loop_closures  predator_ros_interfaces/LoopClosure  every verified pair, accepted or rejected
  ~/overlap_cloud  sensor_msgs/PointCloud2  both clouds of each verified pair (display.OVERLAP_FIELDS)
  ~/loop_markers   visualization_msgs/MarkerArray  loop edges in map_frame, coloured by overlap
  ~/keyframes      geometry_msgs/PoseArray  loop-corrected keyframe poses in map_frame, index = id
  ~/path           nav_msgs/Path  the same poses, stamped with their scan times
  ~/stats          std_msgs/String  JSON counters and timings of the pipeline and the node
  /tf              tf2_msgs/TFMessage  map_frame -> odom_frame (publish_tf)
Markers, keyframes and path are transient-local, so RViz started later still gets the latest.
"""

from __future__ import annotations

import threading
from collections import deque

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from predator_ros.mapping import LoopClosurePipeline, LoopEvent
from predator_ros.messages.display import REJECTED_EDGES_SHOWN
from predator_ros.messages.stamps import output_nanoseconds
from predator_ros.messages.topics import DEPTHS, LATCHED, OUTPUT_TYPES
from predator_ros.ros.conversions import ROS_MESSAGES, RclpyTypes


def _qos(name: str) -> QoSProfile:
    latched = name in LATCHED
    return QoSProfile(
        depth=1 if latched else DEPTHS[name],
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RegistrarPublishers:
    def __init__(self, node, pipeline: LoopClosurePipeline):
        self.node, self.pipeline = node, pipeline
        self._publishers = {
            name: node.create_publisher(RclpyTypes.type(msgtype), "/tf" if name == "tf" else f"~/{name}", _qos(name))
            for name, msgtype in OUTPUT_TYPES.items()
        }
        self._rejected = deque(maxlen=REJECTED_EDGES_SHOWN)
        self._lock = threading.Lock()  # events arrive from the worker and from service calls

    def _publish(self, name: str, msg) -> None:
        """Publish on `name`, unless a signal has shut the context down meanwhile (the stop races the callbacks:
        a publish it catches raised in an executor task nobody awaits, printed after the node's last line)."""
        try:
            self._publishers[name].publish(msg)
        except _rclpy.RCLError:
            if self.node.context.ok():
                raise

    def _now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def event(self, event: LoopEvent, base_frame: str):
        """Publish one verified pair (loop closure, overlap cloud, markers); returns its LoopClosure."""
        msg = ROS_MESSAGES.loop_closure(event, self._now_ns(), self.node.parameters.settings.odom_frame)
        self._publish("loop_closures", msg)
        cloud = ROS_MESSAGES.overlap_cloud(event, base_frame)
        if cloud is not None:
            self._publish("overlap_cloud", cloud)
        if not event.accepted:
            with self._lock:
                self._rejected.append((event.source_id, event.target_id, event.edge_score))
        self.markers()
        return msg

    def markers(self) -> None:
        """~/loop_markers: accepted and recently rejected edges at the current keyframe positions."""
        with self._lock:
            rejected = list(self._rejected)
        accepted = [(loop.source_id, loop.target_id, loop.edge_score) for loop in self.pipeline.loops]
        self._publish(
            "loop_markers",
            ROS_MESSAGES.loop_markers(
                accepted, rejected, self.pipeline.positions(), self._now_ns(), self.node.parameters.settings.map_frame
            ),
        )

    def trajectory(self) -> None:
        """~/keyframes and ~/path from the current loop-corrected keyframe poses."""
        stamps, T_map_base = self.pipeline.path()
        now, frame = self._now_ns(), self.node.parameters.settings.map_frame
        self._publish("keyframes", ROS_MESSAGES.keyframe_poses(T_map_base, now, frame))
        self._publish("path", ROS_MESSAGES.path(stamps, T_map_base, now, frame))

    def map_to_odom(self, scan_stamp: float) -> None:
        settings = self.node.parameters.settings
        if settings.publish_tf:
            stamp = output_nanoseconds(scan_stamp + settings.transform_tolerance)
            self._publish(
                "tf", ROS_MESSAGES.map_to_odom(self.node.T_map_odom(), stamp, settings.map_frame, settings.odom_frame)
            )

    def statistics(self, node_counts: dict) -> None:
        self._publish("stats", ROS_MESSAGES.stats({**self.pipeline.stats.as_dict(), "node": node_counts}))
