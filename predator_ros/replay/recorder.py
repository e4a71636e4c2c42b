"""What `replay_bag --realtime` records of the node: every output topic as received, plus the few
messages it decodes to evaluate the run (loop closures, overlap clouds, path, stats), and the
node's parameters, fetched from its parameter services."""

from __future__ import annotations

import threading
import time

import numpy as np

from predator_ros.evaluation import KeyframeSet, LoopRecord, Trajectory
from predator_ros.outputs.display import OVERLAP_FIELDS


class Recorder:
    """Subscribes to every output of the node (serialised, as received) and keeps the decoded few."""

    def __init__(self, node, node_name: str):
        from geometry_msgs.msg import PoseArray
        from nav_msgs.msg import Path
        from predator_ros_interfaces.msg import LoopClosure
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import PointCloud2
        from std_msgs.msg import String
        from tf2_msgs.msg import TFMessage
        from visualization_msgs.msg import MarkerArray

        classes = {"loop_closures": LoopClosure, "overlap_cloud": PointCloud2, "loop_markers": MarkerArray,
                   "keyframes": PoseArray, "path": Path, "stats": String, "tf": TFMessage}
        self.deserialize = deserialize_message
        self.lock = threading.Lock()
        self.now_ns = 0  # sim time of the latest /clock sent: the record stamp
        self.raw: list[tuple[str, int, bytes]] = []
        self.decoded: dict[str, list] = {name: [] for name in ("loop_closures", "overlap_cloud", "path", "stats",
                                                               "keyframes")}
        for name, cls in classes.items():
            latched = name in ("loop_markers", "keyframes", "path")
            qos = QoSProfile(depth=1 if latched else 100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            topic = "/tf" if name == "tf" else f"{node_name}/{name}"
            node.create_subscription(cls, topic, lambda data, n=name, c=cls: self._on(n, c, data), qos, raw=True)

    def _on(self, name: str, cls, data: bytes) -> None:
        with self.lock:
            self.raw.append((name, self.now_ns, bytes(data)))
            if name in self.decoded:
                self.decoded[name].append(self.deserialize(data, cls))

    def latest(self, name: str):
        with self.lock:
            return self.decoded[name][-1] if self.decoded[name] else None

    def count(self, name: str) -> int:
        with self.lock:
            return len(self.decoded[name])


def node_settings(node, node_name: str) -> dict | None:
    """The node's parameter values by name (None when its parameter services do not answer)."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    from predator_ros.ros.parameters import registrar_specs

    client = AsyncParameterClient(node, node_name)
    if not client.wait_for_services(timeout_sec=10.0):
        return None
    names = [spec.name for spec in registrar_specs()] + ["use_sim_time"]
    future = client.get_parameters(names)
    deadline = time.monotonic() + 10.0
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    if not future.done() or future.result() is None:
        return None
    return {name: parameter_value_to_python(value) for name, value in zip(names, future.result().values)}


def loop_record(msg, method: str) -> LoopRecord:
    from predator_ros.ros.conversions import time_to_seconds, transform_to_matrix

    return LoopRecord(method, msg.source_id, msg.target_id, time_to_seconds(msg.source_stamp),
                      time_to_seconds(msg.target_stamp), transform_to_matrix(msg.t_target_source), msg.accepted,
                      msg.reason or "accepted", msg.source_overlap, msg.target_overlap, msg.inlier_count,
                      msg.inlier_ratio, msg.fitness, msg.rmse)


def overlap_pairs(closures: list, clouds: list, records: list[LoopRecord]) -> dict:
    """Overlap clouds of the accepted loops: the node publishes one per closure that has a result,
    in the same order, stamped with the target keyframe's stamp."""
    from predator_ros.ros.conversions import pointcloud2_to_array, time_to_seconds

    pairs, queue = {}, list(clouds)
    for msg, record in zip(closures, records):
        if "verification failed" in record.reason or "not a finite" in record.reason or not queue:
            continue
        cloud = queue.pop(0)
        if record.accepted and abs(time_to_seconds(cloud.header.stamp) - record.target_stamp) < 1e-6:
            pairs[record.pair] = pointcloud2_to_array(cloud, OVERLAP_FIELDS, drop_nonfinite=False)
    return pairs


def keyframe_set(path_msg, odometry: Trajectory, clouds: dict, voxel_size: float) -> KeyframeSet:
    from predator_ros.ros.conversions import pose_to_matrix, time_to_seconds

    poses = path_msg.poses if path_msg is not None else []
    stamps = np.array([time_to_seconds(p.header.stamp) for p in poses])
    T_map_base = np.array([pose_to_matrix(p.pose) for p in poses]).reshape(-1, 4, 4)
    return KeyframeSet(stamps, odometry.poses_at(stamps).reshape(-1, 4, 4), T_map_base,
                       [clouds.get(round(s, 6)) for s in stamps], voxel_size)
