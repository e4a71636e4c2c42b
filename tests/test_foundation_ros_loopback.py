"""The interfaces work over real DDS on loopback: topics through another process, and services."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import TransformStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from tf2_msgs.msg import TFMessage

from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.messages.decode import pointcloud2_to_array, transform_to_matrix
from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_transform, seconds_to_time
from predator_ros_interfaces.msg import LoopClosure
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

# Another process republishes <prefix>/<kind>_in on <prefix>/<kind>_out, so messages really cross
# the DDS transport (nodes of one process would take Fast DDS's in-process shortcut).
ECHO_TYPES = {"cloud": PointCloud2, "loop": LoopClosure, "tf": TFMessage}
ECHO_SCRIPT = """
import sys
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from predator_ros_interfaces.msg import LoopClosure
from sensor_msgs.msg import PointCloud2
from tf2_msgs.msg import TFMessage

rclpy.init()
node = rclpy.create_node("echo")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
for kind, msg_type in {"cloud": PointCloud2, "loop": LoopClosure, "tf": TFMessage}.items():
    publisher = node.create_publisher(msg_type, f"{sys.argv[1]}/{kind}_out", qos)
    node.create_subscription(msg_type, f"{sys.argv[1]}/{kind}_in", publisher.publish, qos)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""


@pytest.fixture(scope="module")
def echo_prefix():
    prefix = f"/echo_{uuid.uuid4().hex[:12]}"
    process = subprocess.Popen([sys.executable, "-c", ECHO_SCRIPT, prefix], stderr=subprocess.PIPE, text=True)
    yield prefix
    process.send_signal(signal.SIGTERM)
    try:
        _, stderr = process.communicate(timeout=30)
    except subprocess.TimeoutExpired:  # seen once in CI: rclpy's shutdown of the helper hung in the middleware
        process.kill()
        _, stderr = process.communicate()
    assert "Traceback" not in stderr, stderr


def echo_round_trip(make_node, spin_until, echo_prefix, kind, messages):
    """Send messages through the echo process once both directions are matched; return what came back."""
    msg_type, received = ECHO_TYPES[kind], []
    node = make_node("sender")
    subscription = node.create_subscription(msg_type, f"{echo_prefix}/{kind}_out", received.append, RELIABLE)
    publisher = node.create_publisher(msg_type, f"{echo_prefix}/{kind}_in", RELIABLE)
    assert spin_until(
        lambda: publisher.get_subscription_count() == 1 and subscription.get_publisher_count() == 1, timeout_s=20
    ), "DDS discovery with the echo process failed"
    for msg in messages:
        publisher.publish(msg)
    assert spin_until(lambda: len(received) == len(messages)), f"received {len(received)}/{len(messages)}"
    return received


def full_loop_closure() -> LoopClosure:
    """A LoopClosure with every field away from its default, so a lost field shows (the float32
    fields hold values float32 represents exactly, so equality is exact)."""
    msg = LoopClosure(
        source_id=41,
        target_id=7,
        source_stamp=seconds_to_time(1700000100.25),
        target_stamp=seconds_to_time(1700000020.5),
        source_overlap=0.3125,
        target_overlap=0.25,
        inlier_count=812,
        inlier_ratio=0.375,
        fitness=0.625,
        rmse=0.0625,
        accepted=False,
        reason="inlier ratio 0.375 below 0.5",
    )
    msg.header.frame_id = "map"
    msg.header.stamp = seconds_to_time(1700000100.75)
    msg.t_target_source = matrix_to_transform(from_xyz_rpy(3.0, -1.5, 0.2, 0.01, -0.02, np.pi))
    msg.covariance = np.diag([0.01, 0.01, 0.04, 1e-4, 1e-4, 4e-4]).ravel()
    return msg


def test_pointcloud2_arrives_unchanged(make_node, spin_until, echo_prefix):
    rng = np.random.default_rng(0)
    small = array_to_pointcloud2(rng.normal(size=(100, 3)), frame_id="lidar", stamp=seconds_to_time(5.5))
    # A full 128-beam scan is ~2 MB: it has to get through too (reliable QoS).
    scan = array_to_pointcloud2(
        rng.uniform(-80, 80, (131072, 4)), frame_id="lidar", field_names=("x", "y", "z", "intensity")
    )
    received = echo_round_trip(make_node, spin_until, echo_prefix, "cloud", [small, scan])
    assert received[0] == small and received[1] == scan
    np.testing.assert_array_equal(
        pointcloud2_to_array(received[1], ("x", "y", "z", "intensity")),
        pointcloud2_to_array(scan, ("x", "y", "z", "intensity")),
    )


def test_loop_closure_arrives_unchanged(make_node, spin_until, echo_prefix):
    sent = full_loop_closure()
    (received,) = echo_round_trip(make_node, spin_until, echo_prefix, "loop", [sent])
    assert received == sent
    np.testing.assert_allclose(
        transform_to_matrix(received.t_target_source), from_xyz_rpy(3.0, -1.5, 0.2, 0.01, -0.02, np.pi), atol=1e-12
    )


def test_tf_messages_of_the_stand_in_tf2_msgs_arrive(make_node, spin_until, echo_prefix):
    transform = TransformStamped(child_frame_id="base_link", transform=matrix_to_transform(np.eye(4)))
    transform.header.frame_id = "odom"
    sent = TFMessage(transforms=[transform, transform])
    (received,) = echo_round_trip(make_node, spin_until, echo_prefix, "tf", [sent])
    assert received == sent


def test_tf2_msgs_type_hash_matches_upstream():
    """The stand-in is wire- and discovery-compatible with real /tf: same RIHS01 type hash as the
    upstream tf2_msgs/TFMessage definition that rosbags ships for Kilted."""
    from rosbags.typesys import Stores, get_typestore

    described = json.loads((Path(get_package_share_directory("tf2_msgs")) / "msg" / "TFMessage.json").read_text())
    upstream = get_typestore(Stores.ROS2_KILTED).hash_rihs01("tf2_msgs/msg/TFMessage")
    assert described["type_hashes"][0]["hash_string"] == upstream


def test_register_keyframes_service_round_trip(make_node, spin_until, unique_topic):
    guess = from_xyz_rpy(1.0, 2.0, 0.0, 0.0, 0.0, 0.5)

    def answer(request, response):
        # A test-local server: echoes ids and returns the inverse of the guess, so both directions show.
        response.success = True
        response.message = f"registered {request.source_id} -> {request.target_id}"
        response.loop_closure = full_loop_closure()
        response.loop_closure.source_id, response.loop_closure.target_id = request.source_id, request.target_id
        if request.use_initial_guess:
            response.loop_closure.t_target_source = matrix_to_transform(
                invert(transform_to_matrix(request.initial_guess))
            )
        return response

    make_node("server").create_service(RegisterKeyframes, unique_topic, answer)
    client = make_node("client").create_client(RegisterKeyframes, unique_topic)
    assert spin_until(client.service_is_ready)
    future = client.call_async(
        RegisterKeyframes.Request(
            source_id=12, target_id=3, use_initial_guess=True, initial_guess=matrix_to_transform(guess)
        )
    )
    assert spin_until(future.done)
    response = future.result()
    assert response.success and response.message == "registered 12 -> 3"
    assert (response.loop_closure.source_id, response.loop_closure.target_id) == (12, 3)
    assert response.loop_closure.reason == "inlier ratio 0.375 below 0.5"
    np.testing.assert_allclose(transform_to_matrix(response.loop_closure.t_target_source), invert(guess), atol=1e-12)


def test_register_clouds_service_carries_both_clouds(make_node, spin_until, unique_topic):
    rng = np.random.default_rng(1)
    source = rng.normal(size=(2000, 3))
    target = source + [4.0, -2.0, 0.5]

    def answer(request, response):
        # Test-local: the translation between centroids, computed from the decoded request clouds.
        offset = pointcloud2_to_array(request.target).mean(0) - pointcloud2_to_array(request.source).mean(0)
        response.success, response.message = True, "centroid offset"
        (
            response.t_target_source.translation.x,
            response.t_target_source.translation.y,
            response.t_target_source.translation.z,
        ) = (float(v) for v in offset)
        response.inlier_count = request.source.width
        response.elapsed_s = 0.25
        return response

    make_node("server").create_service(RegisterClouds, unique_topic, answer)
    client = make_node("client").create_client(RegisterClouds, unique_topic)
    assert spin_until(client.service_is_ready)
    future = client.call_async(
        RegisterClouds.Request(source=array_to_pointcloud2(source), target=array_to_pointcloud2(target))
    )
    assert spin_until(future.done)
    response = future.result()
    assert response.success and response.inlier_count == 2000 and response.elapsed_s == 0.25
    np.testing.assert_allclose(transform_to_matrix(response.t_target_source)[:3, 3], [4.0, -2.0, 0.5], atol=1e-5)
