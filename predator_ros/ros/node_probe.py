"""A client node that drives a `registrar` from outside over DDS, for the node benchmarks
(predator_ros/benchmarks/node.py, node_stress.py): publishes clouds and odometry, calls the
registration services, and records /tf arrival per scan stamp, loop closures and ~/stats."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import MultiThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from predator_ros.messages.stamps import output_nanoseconds
from predator_ros.ros.conversions import ROS_MESSAGES
from predator_ros.ros.parameters import RELIABILITY_POLICIES
from predator_ros_interfaces.msg import LoopClosure
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes


class NodeProbe:
    """Spun on its own threads; `namespace` is the registrar's (its topics are <namespace>/points, ...)."""

    def __init__(self, namespace: str, reliability: str = "reliable", depth: int = 50):
        rclpy.init()
        self.node = rclpy.create_node("probe", namespace=namespace)
        qos = QoSProfile(depth=depth, reliability=RELIABILITY_POLICIES[reliability])
        reliable = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.points = self.node.create_publisher(PointCloud2, "points", qos)
        self.odometry = self.node.create_publisher(
            Odometry,
            "odom",
            QoSProfile(  # small, never the bottleneck
                depth=max(depth, 100), reliability=RELIABILITY_POLICIES[reliability]
            ),
        )
        # The service clients have a DDS participant of their own, as a caller in another process has: in the
        # flood publisher's, a request waited up to seconds behind its clouds (measured for issue 12).
        self._clients_context = rclpy.Context()
        rclpy.init(context=self._clients_context)
        self._clients = rclpy.create_node("probe_clients", namespace=namespace, context=self._clients_context)
        self.cheap = self._clients.create_client(RegisterKeyframes, "registrar/register_keyframes")
        self.heavy = self._clients.create_client(RegisterClouds, "registrar/register_clouds")
        self.tf_arrival: dict[int, float] = {}  # stamp (ns) -> arrival time
        self.loops, self.stats = [], {}
        self.node.create_subscription(TFMessage, "/tf", self._on_tf, reliable)
        self.node.create_subscription(LoopClosure, "registrar/loop_closures", self.loops.append, reliable)
        self.node.create_subscription(String, "registrar/stats", self._on_stats, reliable)
        self.executor = MultiThreadedExecutor(num_threads=3)
        self.executor.add_node(self.node)
        self._clients_executor = MultiThreadedExecutor(num_threads=2, context=self._clients_context)
        self._clients_executor.add_node(self._clients)
        for executor in (self.executor, self._clients_executor):
            threading.Thread(target=executor.spin, daemon=True).start()

    def _on_tf(self, msg) -> None:
        now = time.perf_counter()
        for transform in msg.transforms:
            self.tf_arrival.setdefault(transform.header.stamp.sec * 10**9 + transform.header.stamp.nanosec, now)

    def _on_stats(self, msg) -> None:
        self.stats = json.loads(msg.data)

    @staticmethod
    def cloud(points: np.ndarray, stamp: float = 0.0, frame_id: str = "velodyne") -> PointCloud2:
        return ROS_MESSAGES.pointcloud2(points, ("x", "y", "z"), output_nanoseconds(stamp), frame_id)

    @staticmethod
    def odometry_message(T_odom_base: np.ndarray, stamp_ns: int) -> Odometry:
        return ROS_MESSAGES.odometry(T_odom_base, stamp_ns, "odom", "velodyne")

    @staticmethod
    def unknown_keyframes_request() -> RegisterKeyframes.Request:
        """A cheap request: ids the node does not hold."""
        return RegisterKeyframes.Request(source_id=999999, target_id=0)

    @staticmethod
    def clouds_request(source: PointCloud2, target: PointCloud2) -> RegisterClouds.Request:
        return RegisterClouds.Request(source=source, target=target)

    def close(self) -> None:
        for executor, node, context in (
            (self._clients_executor, self._clients, self._clients_context),
            (self.executor, self.node, None),
        ):
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)


def bad_clouds() -> list[tuple[str, PointCloud2, tuple[int, int] | None]]:
    """(name, cloud, stamp (sec, nanosec) to give it or None) of every bad kind a flood mixes in."""
    rng = np.random.default_rng(0)
    cloud = NodeProbe.cloud
    duplicate = cloud(rng.uniform(-20, 20, (3000, 3)))
    duplicate.fields = [
        *duplicate.fields,
        ROS_MESSAGES.new(
            "sensor_msgs/msg/PointField", name="x", offset=8, datatype=duplicate.fields[0].datatype, count=1
        ),
    ]
    return [
        ("stamp sec=-5", cloud(rng.uniform(-20, 20, (3000, 3))), (-5, 0)),
        ("stamp sec=2^31-1", cloud(rng.uniform(-20, 20, (3000, 3))), (2**31 - 1, 999999999)),
        ("1e38 coordinates", cloud(rng.uniform(-1, 1, (3000, 3)) * 1e38), None),
        ("one point", cloud(np.array([[1.0, 2.0, 3.0]])), None),
        ("5000 identical points", cloud(np.tile([[4.0, 5.0, 6.0]], (5000, 1))), None),
        ("duplicate x field", duplicate, None),
    ]
