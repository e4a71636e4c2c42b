"""The registrar over loopback DDS under hostile input: stamps no ROS Time output can carry are refused
(with and without /tf) and the node goes on; one far-future stamp costs one scan; a burst of clouds faster
than odometry is shed from the oldest, every cloud accounted for; cheap requests answer while a registration
runs, too many heavy ones are answered "busy" instead of piling up, and a burst of 50 concurrent requests to
each service gets 50 answers."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from registration_scene import scan, street_scene
from ros_node_harness import START_STAMP, running_registrar, wait_for
from std_srvs.srv import Trigger

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.mapping.scan_intake import InputBook, ScanBacklog, StreamGaps
from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_pose
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes, Relocalize

FPFH = {"verification.method": "fpfh_ransac", "reliability": "reliable"}
BAD_STAMPS = [(-5, 0), (2147483647, 999999999), (2147483640, 0), (100, 2_000_000_000)]  # 3rd: + tolerance overflows
BURST = 50  # concurrent requests to each service


def stamped_cloud(points: np.ndarray, sec: int, nanosec: int):
    cloud = array_to_pointcloud2(points, frame_id="velodyne")
    cloud.header.stamp.sec, cloud.header.stamp.nanosec = sec, nanosec
    return cloud


@pytest.mark.parametrize("publish_tf", [True, False])
def test_stamps_outputs_cannot_carry_are_refused_and_the_node_goes_on(ros_context, publish_tf):
    points = np.random.default_rng(0).uniform(-20, 20, (3000, 3))
    with running_registrar(
        ros_context, {**FPFH, "odometry_topic": "odom", "publish_tf": publish_tf, "publish_period_s": 0.05}
    ) as harness:
        for sec, nanosec in BAD_STAMPS:
            odometry = Odometry(child_frame_id="velodyne")
            odometry.header.frame_id, odometry.pose.pose = "odom", matrix_to_pose(np.eye(4))
            odometry.header.stamp.sec, odometry.header.stamp.nanosec = sec, nanosec
            harness.odometry.publish(odometry)
            handled = harness.node.intake.clouds_rejected
            harness.points.publish(stamped_cloud(points, sec, nanosec))
            assert wait_for(lambda: harness.node.intake.clouds_rejected > handled, 10)
        assert wait_for(
            lambda: (
                harness.node.intake.rejected["bad_stamp"]
                == harness.node.intake.rejected["bad_odometry"]
                == len(BAD_STAMPS)
            )
        )
        for i in range(3):  # still alive: good clouds become keyframes, and the trajectory timer publishes
            harness.send_scan(points, START_STAMP + i, T_odom_base=from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0))
        assert wait_for(lambda: harness.node.pipeline.keyframes.next_id == 3)
        assert wait_for(lambda: harness.received["path"] and len(harness.received["path"][-1].poses) == 3)
        assert bool(harness.received["tf"]) == publish_tf


def test_one_far_future_stamp_costs_one_scan_and_the_next_ones_are_mapped(ros_context):
    points = np.random.default_rng(2).uniform(-20, 20, (3000, 3))
    with running_registrar(ros_context, {**FPFH, "odometry_topic": "odom"}) as harness:
        for i, stamp in enumerate([100, 101, 102, 2_000_000_000, 103, 104, 105, 106, 107]):
            harness.send_scan(points, stamp, T_odom_base=from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0))
        node = harness.node
        assert wait_for(lambda: node.pipeline.keyframes.next_id == 8), node.summary()
        assert node.pipeline.stats.dropped == {"stamp_jump": 1, "odometry_stamp_jump": 1}


def test_a_burst_faster_than_odometry_is_shed_oldest_first_and_accounted(ros_context):
    world = street_scene(seed=3)
    scans = [scan(world, from_xyz_rpy(-10 + 0.5 * i, 0, 1.7, 0, 0, 0), 30.0, seed=i) for i in range(20)]
    with running_registrar(ros_context, {**FPFH, "scan.backlog": 2, "depth": 50}) as harness:  # KISS-ICP
        for i, points in enumerate(scans):  # all at once: odometry takes ~0.1 s a scan
            harness.points.publish(stamped_cloud(points, 100 + i, 0))
        node = harness.node
        assert wait_for(lambda: node.intake.clouds_taken == len(scans) and len(node.intake.backlog) == 0, 60)
        assert wait_for(lambda: node.pipeline.stats.counts["scans"] + node.intake.backlog.shed == len(scans), 60)
        assert node.intake.backlog.shed > 0 and node.intake.clouds_received == len(scans) - node.intake.backlog.shed
        # the newest is always kept (its stamp reaches odometry once the scan in flight is done)
        assert wait_for(lambda: node.pipeline.odometry.newest_scan == 100 + len(scans) - 1, 60)
        stats = node.counts()
        assert stats["clouds_shed"] == node.intake.backlog.shed and stats["clouds_missing_by_stamp"] == 0


def test_cheap_requests_answer_while_a_registration_runs_and_excess_heavy_ones_are_busy(ros_context):
    rng = np.random.default_rng(1)
    heavy = RegisterClouds.Request(
        source=array_to_pointcloud2(rng.uniform(-30, 30, (15000, 3))),
        target=array_to_pointcloud2(rng.uniform(-30, 30, (15000, 3))),
    )
    with running_registrar(ros_context, {**FPFH, "odometry_topic": "odom"}) as harness:
        assert harness.register_clouds.wait_for_service(timeout_sec=20)
        services = harness.node.service_handlers
        heavy_calls = [harness.register_clouds.call_async(heavy) for _ in range(services.WAITING + 2)]
        assert wait_for(services.busy, 20)
        cheap = harness.call(harness.register_keyframes, RegisterKeyframes.Request(source_id=999, target_id=3))
        assert not cheap.success and cheap.message.startswith("unknown keyframe id 999")
        assert services.busy(), "the registration ended before the cheap answer: make it heavier"
        assert wait_for(lambda: all(call.done() for call in heavy_calls), 180)
        messages = [call.result().message for call in heavy_calls]
        assert sum(message.startswith("busy:") for message in messages) >= 1, messages
        assert (
            sum(
                call.result().success or not message.startswith("busy:") for call, message in zip(heavy_calls, messages)
            )
            >= 1
        ), messages


def test_every_one_of_a_burst_of_concurrent_requests_to_each_service_is_answered(ros_context, tmp_path):
    """Beyond the middleware's default depth (10) of a service's requests, a burst used to lose all but the newest
    10 while the executor took them one at a time: their callers waited for ever. The caller here is another
    process's: a participant and an executor of its own. Its client keeps as many responses as it has calls in
    flight: with the default depth of 10 a caller slower to take its responses than the node is to answer loses
    them on its own side (seen once on a loaded machine: exactly 10 of 50), which no server can prevent."""
    rng = np.random.default_rng(4)
    cloud = array_to_pointcloud2(rng.uniform(-20, 20, (600, 3)))
    caller_context = rclpy.Context()
    rclpy.init(context=caller_context)
    caller = rclpy.create_node("caller", context=caller_context)
    executor = SingleThreadedExecutor(context=caller_context)
    executor.add_node(caller)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:
        with running_registrar(ros_context, {**FPFH, "save_directory": str(tmp_path)}) as harness:
            name = harness.node.get_fully_qualified_name()
            cases = [  # (type, service, request, what each answer starts with unless "busy:")
                (RegisterKeyframes, "register_keyframes", RegisterKeyframes.Request(source_id=999), "unknown keyframe"),
                (RegisterClouds, "register_clouds", RegisterClouds.Request(source=cloud, target=cloud), "fpfh_ransac:"),
                (Trigger, "save_keyframes", Trigger.Request(), "saved 0 keyframes"),
                (Relocalize, "relocalize", Relocalize.Request(cloud=cloud), "not found"),
            ]
            for srv_type, service, request, answer in cases:
                client = caller.create_client(srv_type, f"{name}/{service}", qos_profile=QoSProfile(depth=BURST))
                assert client.wait_for_service(timeout_sec=20)
                calls = [client.call_async(request) for _ in range(BURST)]
                assert wait_for(lambda: all(call.done() for call in calls), 60), (
                    f"{service}: {sum(call.done() for call in calls)} of {BURST} answered"
                )
                messages = [call.result().message for call in calls]
                assert all(m.startswith(("busy:", answer)) for m in messages), messages
                assert any(m.startswith(answer) for m in messages), messages
    finally:
        executor.shutdown()
        caller.destroy_node()
        rclpy.try_shutdown(context=caller_context)


def test_stamp_gaps_count_missing_clouds_but_not_wild_stamps():
    gaps = StreamGaps()
    stamps = [100 + 0.1 * i for i in range(10)] + [101.3, 2**31 - 1.0, 101.4, 101.4, 101.35, 101.8, 1e6, 101.9]
    for stamp in stamps:
        gaps.add(stamp)
    assert gaps.missing == 3 + 3  # 101.0, 101.1, 101.2 and 101.5, 101.6, 101.7 never came


def test_the_backlog_thins_evenly_so_the_consumer_sees_short_gaps_not_one_long_one():
    # A 2 s stall of the consumer over a 1 s backlog of 10 scans at 10 Hz: every second scan stays, not the last 10.
    backlog = ScanBacklog(size=10, max_bytes=2**30)
    for i in range(20):
        backlog.put(i)
    kept = [backlog.get(timeout=0.0) for _ in range(len(backlog))]
    assert backlog.shed == 10 and kept[-1] == 19 and max(np.diff([-1, *kept])) <= 2
    # A steady overload (the consumer takes 2 of every 3 scans): the scans it gets are at most 2 apart.
    got = []
    for i in range(300):
        backlog.put(i)
        if i % 3:
            got.append(backlog.get(timeout=0.0))
    assert backlog.shed > 50 and max(np.diff(got)) <= 2


def test_verification_yields_while_clouds_wait_for_the_odometry_or_the_mapping():
    book = InputBook(ScanBacklog(size=10, max_bytes=2**30), ScanBacklog(size=10, max_bytes=2**30))
    for i in range(3):
        book.backlog.put(i)
    assert book.behind(2) and not book.behind(3)
    while book.backlog.get(timeout=0.0) is not None:
        pass
    book.mapping.put("scan", shed=False)
    assert not book.behind(2) and book.behind(0)


def test_the_backlog_is_bounded_in_bytes_too_and_keeps_the_newest():
    backlog = ScanBacklog(size=10, max_bytes=5000)
    for i in range(6):
        backlog.put(i, 2000)
    assert len(backlog) == 2 and backlog.shed == 4 and backlog.bytes == 4000
    backlog.put("huge", 50_000)  # bigger than the bound alone: kept, the rest shed
    assert len(backlog) == 1 and backlog.get(timeout=0.0) == "huge" and backlog.bytes == 0
