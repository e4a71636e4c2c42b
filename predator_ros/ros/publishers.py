"""The registrar's outputs: one publisher per topic, fed from the pipeline's events and state.

Topics (private ones under the node name, e.g. /registrar/loop_closures):
  ~/loop_closures  predator_ros_interfaces/LoopClosure  every verified pair, accepted or rejected
  ~/overlap_cloud  sensor_msgs/PointCloud2  both clouds of each verified pair (messages.OVERLAP_FIELDS)
  ~/loop_markers   visualization_msgs/MarkerArray  loop edges in map_frame, coloured by overlap
  ~/keyframes      geometry_msgs/PoseArray  loop-corrected keyframe poses in map_frame, index = id
  ~/path           nav_msgs/Path  the same poses, stamped with their scan times
  ~/stats          std_msgs/String  JSON counters and timings of the pipeline and the node
  /tf              tf2_msgs/TFMessage  map_frame -> odom_frame (publish_tf)
Markers, keyframes and path are transient-local, so RViz started later still gets the latest.
"""

from __future__ import annotations

import json
import threading
from collections import deque

from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Path
from predator_ros_interfaces.msg import LoopClosure
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header, String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from predator_ros.mapping import LoopClosurePipeline, LoopEvent
from predator_ros.ros import messages
from predator_ros.ros.conversions import output_time

REJECTED_EDGES_SHOWN = 500  # the most recent rejected pairs drawn in ~/loop_markers


def _qos(depth: int, latched: bool = False) -> QoSProfile:
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class RegistrarPublishers:
    def __init__(self, node, pipeline: LoopClosurePipeline):
        self.node, self.pipeline = node, pipeline
        self.loop_closures = node.create_publisher(LoopClosure, "~/loop_closures", _qos(100))
        self.overlap_cloud = node.create_publisher(PointCloud2, "~/overlap_cloud", _qos(5))
        self.loop_markers = node.create_publisher(MarkerArray, "~/loop_markers", _qos(1, latched=True))
        self.keyframes = node.create_publisher(PoseArray, "~/keyframes", _qos(1, latched=True))
        self.path = node.create_publisher(Path, "~/path", _qos(1, latched=True))
        self.stats = node.create_publisher(String, "~/stats", _qos(10))
        self.tf = node.create_publisher(TFMessage, "/tf", _qos(100))
        self._rejected = deque(maxlen=REJECTED_EDGES_SHOWN)
        self._lock = threading.Lock()  # events arrive from the worker and from service calls

    def _header(self, frame_id: str) -> Header:
        return Header(stamp=self.node.get_clock().now().to_msg(), frame_id=frame_id)

    def event(self, event: LoopEvent, base_frame: str) -> LoopClosure:
        """Publish one verified pair (loop closure, overlap cloud, markers); returns its LoopClosure."""
        settings = self.node.parameters.settings
        msg = messages.loop_closure(event, self.node.get_clock().now().to_msg(), settings.odom_frame)
        self.loop_closures.publish(msg)
        cloud = messages.overlap_cloud(event, base_frame, output_time(event.target_stamp))
        if cloud is not None:
            self.overlap_cloud.publish(cloud)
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
        self.loop_markers.publish(messages.loop_markers(accepted, rejected, self.pipeline.positions(),
                                                        self._header(self.node.parameters.settings.map_frame)))

    def trajectory(self) -> None:
        """~/keyframes and ~/path from the current loop-corrected keyframe poses."""
        stamps, T_map_base = self.pipeline.path()
        header = self._header(self.node.parameters.settings.map_frame)
        self.keyframes.publish(messages.keyframe_poses(T_map_base, header))
        self.path.publish(messages.path(stamps, T_map_base, header))

    def map_to_odom(self, scan_stamp: float) -> None:
        settings = self.node.parameters.settings
        if settings.publish_tf:
            stamp = output_time(scan_stamp + settings.transform_tolerance)
            self.tf.publish(messages.map_to_odom(self.pipeline.T_map_odom(), stamp, settings.map_frame,
                                                 settings.odom_frame))

    def statistics(self, node_counts: dict) -> None:
        self.stats.publish(String(data=json.dumps({**self.pipeline.stats.as_dict(), "node": node_counts})))
