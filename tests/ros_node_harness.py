"""A running registrar for tests: the real node plus a probe node (publishers of the inputs, subscribers
of every output, service clients) in one rclpy context, spun by a MultiThreadedExecutor on a thread.

Each harness lives in a namespace of its own, so topics of one test never reach another.
"""

from __future__ import annotations

import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry, Path
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_pose, seconds_to_time
from predator_ros.ros.registrar_node import RegistrarNode
from predator_ros_interfaces.msg import LoopClosure
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
OUTPUTS = {
    "loop_closures": (LoopClosure, RELIABLE),
    "overlap_cloud": (PointCloud2, RELIABLE),
    "loop_markers": (MarkerArray, LATCHED),
    "keyframes": (PoseArray, LATCHED),
    "path": (Path, LATCHED),
    "stats": (String, RELIABLE),
}
START_STAMP = 100.0  # s, scan i is stamped START_STAMP + times[i]


def wait_for(predicate, timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.02)
    return bool(predicate())


class Harness:
    def __init__(self, node: RegistrarNode, probe: Node):
        self.node, self.probe = node, probe
        self.received: dict[str, list] = {name: [] for name in (*OUTPUTS, "tf")}
        prefix = node.get_fully_qualified_name()
        for name, (msg_type, qos) in OUTPUTS.items():
            probe.create_subscription(msg_type, f"{prefix}/{name}", self.received[name].append, qos)
        probe.create_subscription(TFMessage, "/tf", self.received["tf"].append, RELIABLE)
        self.points = probe.create_publisher(PointCloud2, "points", RELIABLE)
        self.odometry = probe.create_publisher(Odometry, "odom", RELIABLE)
        self.register_keyframes = probe.create_client(RegisterKeyframes, f"{prefix}/register_keyframes")
        self.register_clouds = probe.create_client(RegisterClouds, f"{prefix}/register_clouds")
        self.save_keyframes = probe.create_client(Trigger, f"{prefix}/save_keyframes")

    def connected(self, timeout_s: float = 20.0) -> bool:
        """True once DDS discovery matched the inputs, and the odometry when the node listens to it."""
        wants_odometry = bool(self.node.parameters.settings.odometry_topic)
        return wait_for(
            lambda: (
                self.points.get_subscription_count() >= 1
                and (self.odometry.get_subscription_count() >= 1 or not wants_odometry)
            ),
            timeout_s,
        )

    def call(self, client, request, timeout_s: float = 60.0):
        assert client.wait_for_service(timeout_sec=20.0), f"service {client.srv_name} not available"
        future = client.call_async(request)
        assert wait_for(future.done, timeout_s), f"no answer from {client.srv_name}"
        return future.result()

    def send_scan(
        self,
        points: np.ndarray,
        stamp: float,
        frame_id: str = "velodyne",
        T_odom_base: np.ndarray | None = None,
        timeout_s: float = 20.0,
        point_times: np.ndarray | None = None,
    ) -> None:
        """Publish odometry (if given) and the cloud (with a float32 `time` field of `point_times`, s from the
        stamp, if given), then wait until the node has taken the cloud in."""
        handled = self.node.intake.clouds_received + self.node.intake.clouds_rejected
        if T_odom_base is not None:
            odometry = Odometry(child_frame_id=frame_id, pose=Odometry().pose)
            odometry.header.frame_id, odometry.header.stamp = "odom", seconds_to_time(stamp)
            odometry.pose.pose = matrix_to_pose(T_odom_base)
            self.odometry.publish(odometry)
        fields = ("x", "y", "z") if point_times is None else ("x", "y", "z", "time")
        values = points if point_times is None else np.column_stack([points, point_times])
        self.points.publish(array_to_pointcloud2(values, frame_id, seconds_to_time(stamp), fields))
        assert wait_for(
            lambda: self.node.intake.clouds_received + self.node.intake.clouds_rejected > handled, timeout_s
        ), f"the node did not take in the cloud at {stamp} s"


@contextmanager
def running_registrar(context, parameters: dict | None = None):
    """A RegistrarNode with these parameter overrides (and `points`/`odom` in its namespace) and a probe.
    Keyframe spacing is fixed unless a test says otherwise: send_scan feeds clouds as fast as the node takes them
    in, faster than a sensor, and keyframe.backlog_widening would make keyframe ids depend on the machine's load."""
    namespace = f"/t_{uuid.uuid4().hex[:10]}"
    parameters = {"keyframe.backlog_widening": 0.0, **(parameters or {})}
    overrides = [Parameter(name, value=value) for name, value in parameters.items()]
    node = RegistrarNode(context=context, namespace=namespace, parameter_overrides=overrides)
    probe = Node("probe", context=context, namespace=namespace)
    executor = MultiThreadedExecutor(num_threads=10, context=context)  # the registrar needs 4 (EXECUTOR_THREADS)
    for each in (node, probe):
        executor.add_node(each)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        harness = Harness(node, probe)
        assert harness.connected(), "the probe and the registrar did not discover each other"
        yield harness
    finally:
        executor.shutdown()
        thread.join(timeout=30)
        probe.destroy_node()
        node.destroy_node()


# ---- a generated drive with a low-overlap revisit ------------------------------------------------------


def revisit_drive(count: int | None = None):
    """(scans (N, 3) list, truth T_scan0_scan_i (N, 4, 4), drifting odometry (N, 4, 4), times (N,)),
    of the first `count` scans (default all).

    A 16-beam drive of 125 scans through a small synthetic town that comes back past its start
    after 100 m in the opposite direction, 3.5-4 m to the side (scans 106-124 revisit 0-14).
    Odometry drifts 0.5 % in scale and 0.02 deg/m in heading: about 2.5 m off after the loop.
    """
    from predator_ros.data.synthetic import STYLES, plan_drive

    drive = plan_drive(
        5, 125, replace(STYLES["grid"], cells=(2, 2), block=(60.0, 75.0)), 16, scan_spacing=1.0, min_revisits=1
    )
    truth = drive.poses[:count]
    bias = from_xyz_rpy(0.005, 0.0, 0.0, 0.0, 0.0, np.radians(0.02))  # per scan, about 1 m
    odometry = [truth[0]]
    for a, b in zip(truth[:-1], truth[1:]):
        odometry.append(odometry[-1] @ invert(a) @ b @ bias)
    scans = [drive.scan(i)[:, :3].astype(np.float64) for i in range(len(truth))]
    return scans, truth, np.array(odometry), drive.times[:count]


def scan_index(times: np.ndarray, stamp_s: float) -> int:
    """Index of the scan published at `stamp_s` (START_STAMP + times[i])."""
    index = int(np.argmin(np.abs(times + START_STAMP - stamp_s)))
    assert abs(times[index] + START_STAMP - stamp_s) < 1e-4, f"no scan at {stamp_s}"
    return index
