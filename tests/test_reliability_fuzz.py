"""Fuzzing: 1000 random PointCloud2 and Odometry messages and service requests (headers, fields and data
anything their types can carry) go through the registrar's own input path and services, and a smaller
sample over loopback DDS; none stops the node or the pipeline, and a good stream is still mapped after.
Header stamps alone: after any stamp of the int32 x uint32 range (nanosec >= 1e9 included), the stream
that was being mapped is mapped again at once (or, after a stamp the node took, within scan.timeline_restart
scans)."""

from __future__ import annotations

import time

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from ros_node_harness import running_registrar, wait_for
from sensor_msgs.msg import PointCloud2, PointField

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.messages.stamps import STAMP_RANGE
from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_pose
from predator_ros.ros.registrar_node import RegistrarNode
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes

MESSAGES = 1000
HEADERS = 100
PARAMETERS = {"verification.method": "fpfh_ransac", "odometry_topic": "odom", "reliability": "reliable"}
NAMES = ("x", "y", "z", "intensity", "ring", "", "X", "x ")
SPECIAL = (0.0, -0.0, 1e38, -1e38, 1e308, float("nan"), float("inf"), -float("inf"), 5e-324)


def random_stamp(rng, header) -> None:
    header.stamp.sec = int(rng.choice([0, -5, 1, 100, 2**31 - 1, -(2**31), int(rng.integers(-(2**31), 2**31))]))
    header.stamp.nanosec = int(rng.choice([0, 999_999_999, 2**32 - 1, int(rng.integers(0, 2**32))]))
    header.frame_id = rng.choice(["velodyne", "", "odom", "\u00e9\u0000x" if rng.random() < 0.1 else "lidar"])


def random_cloud(rng) -> PointCloud2:
    """A PointCloud2 of any layout: a good one with damage, or random fields over random bytes."""
    if rng.random() < 0.4:
        points = (
            rng.choice(SPECIAL, (int(rng.integers(0, 60)), 3))
            if rng.random() < 0.3
            else rng.uniform(-50, 50, (int(rng.integers(0, 400)), 3))
        )
        msg = array_to_pointcloud2(points)
    else:
        msg = PointCloud2()
        msg.fields = [
            PointField(
                name=str(rng.choice(NAMES)),
                offset=int(rng.choice([0, 4, 8, 12, 2**32 - 1])),
                datatype=int(rng.integers(0, 12)),
                count=int(rng.choice([0, 1, 1, 1, 3])),
            )
            for _ in range(int(rng.integers(0, 6)))
        ]
        msg.height, msg.width = int(rng.choice([0, 1, 1, 2, 2**32 - 1])), int(rng.integers(0, 300))
        msg.point_step = int(rng.choice([0, 1, 12, 16, 32, 2**32 - 1]))
        msg.row_step = int(rng.choice([0, msg.point_step * msg.width % 2**32, 2**32 - 1]))
        msg.data = rng.integers(0, 256, int(rng.integers(0, 5000)), dtype=np.uint8).tobytes()
    msg.is_bigendian = bool(rng.random() < 0.3)
    if rng.random() < 0.2 and len(msg.data):
        msg.data = msg.data[: int(rng.integers(0, len(msg.data)))]
    random_stamp(rng, msg.header)
    return msg


def random_odometry(rng) -> Odometry:
    msg = Odometry(child_frame_id="velodyne")
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in rng.choice(SPECIAL + (1.0, 2.0), 3))
    q = rng.choice(SPECIAL + (1.0, 0.5), 4) if rng.random() < 0.5 else rng.normal(size=4)
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = (float(v) for v in q)
    random_stamp(rng, msg.header)
    return msg


def random_keyframes_request(rng) -> RegisterKeyframes.Request:
    request = RegisterKeyframes.Request(
        source_id=int(rng.integers(-(2**63), 2**63)) if rng.random() < 0.5 else int(rng.integers(-2, 5)),
        target_id=int(rng.integers(-2, 5)),
    )
    request.use_initial_guess = bool(rng.random() < 0.5)
    q = rng.choice(SPECIAL + (1.0,), 4)
    rotation = request.initial_guess.rotation
    rotation.x, rotation.y, rotation.z, rotation.w = (float(v) for v in q)
    return request


def process(node: RegistrarNode, cloud: PointCloud2) -> None:
    """What the node does with a cloud, here and now: the check on arrival, then the scan thread's part."""
    stamp = node.inputs.stamp(cloud.header, "a cloud", "bad_stamp")
    if stamp is not None:
        node.inputs.process_cloud(cloud, stamp, time.perf_counter())


def test_a_thousand_random_inputs_never_stop_the_node(ros_context):
    rng = np.random.default_rng(12)
    node = RegistrarNode(
        context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in PARAMETERS.items()]
    )
    try:
        services = node.service_handlers
        for _ in range(MESSAGES):
            kind = rng.random()
            if kind < 0.6:
                process(node, random_cloud(rng))
            elif kind < 0.85:
                node.inputs.on_odometry(random_odometry(rng))
            elif kind < 0.95:
                response = services.register_keyframes(random_keyframes_request(rng), RegisterKeyframes.Response())
                assert not response.success and response.message
            else:
                request = RegisterClouds.Request(source=random_cloud(rng), target=random_cloud(rng))
                response = services.register_clouds(request, RegisterClouds.Response())
                assert response.message
        assert node.intake.rejected["processing_failed"] == 0, node.summary()
        # Still mapping: a good stream with its odometry becomes keyframes (a new timeline at worst).
        before, points = node.pipeline.keyframes.next_id, rng.uniform(-20, 20, (3000, 3))
        for i in range(node.pipeline.config.scan.timeline_restart + 1):
            send_good_scan(node, points, 1000.0 + i, 2.0 * i)
        assert node.pipeline.keyframes.next_id > before, node.summary()
    finally:
        node.destroy_node()


def stamped(msg, sec: int, nanosec: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


def odometry_at(x: float, sec: int, nanosec: int) -> Odometry:
    odometry = Odometry(child_frame_id="velodyne")
    odometry.header.frame_id, odometry.pose.pose = "odom", matrix_to_pose(from_xyz_rpy(x, 0, 0, 0, 0, 0))
    return stamped(odometry, sec, nanosec)


def send_good_scan(node: RegistrarNode, points: np.ndarray, stamp: float, x: float) -> None:
    sec, nanosec = divmod(round(stamp * 1e9), 10**9)
    node.inputs.on_odometry(odometry_at(x, sec, nanosec))
    process(node, stamped(array_to_pointcloud2(points, frame_id="velodyne"), sec, nanosec))


def fuzzed_stamp(rng, stream_s: float) -> tuple[int, int]:
    """(sec, nanosec) anywhere in int32 x uint32, at its edges, or close to the stream's stamp (taken or not)."""
    near = int(stream_s) + int(rng.choice([-3600, -61, -59, -1, 0, 1, 30, 59, 61, 3600]))
    sec = int(rng.choice([near, near, 0, 1, -1, 2**31 - 1, -(2**31), 2**31 - 11, int(rng.integers(-(2**31), 2**31))]))
    nanosec = int(rng.choice([0, 999_999_999, 10**9, 2 * 10**9, 2**32 - 1, int(rng.integers(0, 2**32))]))
    return sec, nanosec


def test_after_any_header_stamp_the_stream_is_mapped_again(ros_context):
    rng = np.random.default_rng(15)
    node = RegistrarNode(
        context=ros_context,
        parameter_overrides=[
            Parameter(k, value=v)
            for k, v in {**PARAMETERS, "loop.place_recognition": "none", "keyframe.backlog_widening": 0.0}.items()
        ],
    )
    try:
        restart, points = node.pipeline.config.scan.timeline_restart, rng.uniform(-20, 20, (1000, 3))
        stamp, x, wild_taken = 100.0, 0.0, 0
        for _ in range(HEADERS):
            sec, nanosec = fuzzed_stamp(rng, stamp)
            node.inputs.on_odometry(odometry_at(x, sec, nanosec))
            process(node, stamped(array_to_pointcloud2(points, frame_id="velodyne"), sec, nanosec))
            before, restarts = node.pipeline.keyframes.next_id, node.pipeline.stats.counts["timeline_restarts"]
            wild_taken += node.pipeline.scan_timeline.newest == sec + nanosec * 1e-9
            for _ in range(restart + 1):  # the stream goes on where it was
                stamp, x = stamp + 0.1, x + 2.0
                send_good_scan(node, points, stamp, x)
                if node.pipeline.keyframes.next_id > before:
                    break
            assert node.pipeline.keyframes.next_id > before, ((sec, nanosec), node.summary())
            if nanosec >= 10**9:
                assert node.pipeline.stats.counts["timeline_restarts"] == restarts  # refused, not sec + 1
        assert node.intake.rejected["bad_stamp"] > HEADERS / 4 and wild_taken > 0, node.summary()
        assert node.intake.rejected["processing_failed"] == 0, node.summary()
    finally:
        node.destroy_node()


def test_random_scans_and_odometry_never_stop_the_pipeline():
    rng = np.random.default_rng(13)
    config = with_updates(MappingConfig(), {"pose_graph.enabled": False})
    pipeline = LoopClosurePipeline(config, lambda source, target, init: None)
    stamps = SPECIAL + (1.0, 2.0, -3.0, 2.0**31)
    for _ in range(MESSAGES):
        stamp = float(rng.choice(stamps)) if rng.random() < 0.3 else float(rng.uniform(0, 100))
        if rng.random() < 0.5:
            shape = (int(rng.integers(0, 50)), int(rng.choice([3, 3, 3, 2, 4])))
            pipeline.process_scan(
                stamp, rng.choice(SPECIAL + (1.0, -7.5), shape) if rng.random() < 0.5 else rng.uniform(-30, 30, shape)
            )
        else:
            T = np.eye(4)
            T[:3, 3] = rng.choice(SPECIAL + (1.0,), 3)
            pipeline.add_odometry(stamp, T)
    assert pipeline.stats.counts["scans"] > 0 and sum(pipeline.stats.dropped.values()) > 0


def test_random_clouds_over_dds_never_stop_the_node(ros_context):
    rng = np.random.default_rng(14)
    with running_registrar(ros_context, {**PARAMETERS, "depth": 200}) as harness:  # a burst: none overwritten
        for _ in range(60):
            harness.points.publish(random_cloud(rng))
            harness.odometry.publish(random_odometry(rng))
        node = harness.node
        assert wait_for(lambda: node.intake.clouds_taken == 60 and len(node.intake.backlog) == 0, 30)
        # A stream near the end of the stamp range: after any fuzzed stamp the node took, or a new timeline
        restart, points = node.pipeline.config.scan.timeline_restart, rng.uniform(-20, 20, (3000, 3))
        stamps = [STAMP_RANGE[1] - 1.0 - 0.1 * (restart - i) for i in range(restart + 1)]
        for i, stamp in enumerate(stamps):
            harness.send_scan(points, stamp, T_odom_base=from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0))
        assert wait_for(
            lambda: node.pipeline.keyframes.next_id >= 1 and node.pipeline.keyframes.stamps[-1] == stamps[-1]
        )
        assert node.intake.rejected["processing_failed"] == 0, node.summary()
