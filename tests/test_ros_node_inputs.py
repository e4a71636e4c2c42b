"""What the registrar takes in and where it puts it: clouds of any layout, malformed clouds (counted,
never fatal), odometry from a topic or from KISS-ICP, frames and /tf as parameters say."""

from __future__ import annotations

import json

import numpy as np
from rclpy.parameter import Parameter
from registration_scene import scan, street_scene
from ros_node_harness import START_STAMP, revisit_drive, running_registrar, wait_for

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.ros.conversions import array_to_pointcloud2, seconds_to_time

FPFH = {"verification.method": "fpfh_ransac", "reliability": "reliable"}


def malformed_clouds():
    """(name, PointCloud2, reason the node counts it under)."""
    good = lambda: array_to_pointcloud2(np.ones((50, 3)), frame_id="velodyne")  # noqa: E731
    no_z, step, truncated, row = good(), good(), good(), good()
    no_z.fields = no_z.fields[:2]
    step.point_step = 8  # z would end at byte 12
    truncated.data = truncated.data[:-7]
    row.row_step = 11
    nan = array_to_pointcloud2(np.full((50, 3), np.nan), frame_id="velodyne")
    empty = array_to_pointcloud2(np.zeros((0, 3)), frame_id="velodyne")
    return [
        ("missing z", no_z, "malformed"),
        ("point_step", step, "malformed"),
        ("truncated", truncated, "malformed"),
        ("row_step", row, "malformed"),
        ("all NaN", nan, "no_finite_points"),
        ("empty", empty, "no_finite_points"),
    ]


def test_malformed_clouds_are_counted_and_the_node_goes_on(ros_context):
    with running_registrar(ros_context, {**FPFH, "odometry_topic": "odom"}) as harness:
        for i, (_, cloud, _) in enumerate(malformed_clouds()):
            cloud.header.stamp = seconds_to_time(START_STAMP + i)
            handled = harness.node.intake.clouds_rejected
            harness.points.publish(cloud)
            assert wait_for(lambda: harness.node.intake.clouds_rejected > handled, 10)
        assert dict(harness.node.intake.rejected) == {"malformed": 4, "no_finite_points": 2}
        # Still alive: a good cloud with its odometry becomes the first keyframe.
        harness.send_scan(np.random.default_rng(0).uniform(-20, 20, (3000, 3)), START_STAMP + 10, T_odom_base=np.eye(4))
        assert wait_for(lambda: harness.node.pipeline.keyframes.next_id == 1)
        assert "skipped 6 unusable" in harness.node.summary()
        assert harness.node.intake.clouds_received == 1 and harness.node.intake.points_received == 3000


def test_foreign_layouts_are_decoded(ros_context):
    """float64 coordinates, an intensity field, big-endian bytes, organised with NaN returns."""
    points = np.random.default_rng(1).uniform(-20, 20, (4, 25, 3))
    points[0, :5] = np.nan
    cloud = array_to_pointcloud2(
        np.concatenate([points.reshape(-1, 3), np.ones((100, 1))], axis=1), field_names=("x", "y", "z", "intensity")
    )
    values = np.column_stack([points.reshape(-1, 3), np.ones(100)]).astype(">f8")
    cloud.height, cloud.width, cloud.is_bigendian = 4, 25, True
    for k, field in enumerate(cloud.fields):
        field.datatype, field.offset = field.FLOAT64, 8 * k
    cloud.point_step, cloud.row_step, cloud.data = 32, 32 * 25, values.tobytes()
    with running_registrar(ros_context, {**FPFH, "odometry_topic": "odom"}) as harness:
        harness.points.publish(cloud)
        assert wait_for(lambda: harness.node.intake.clouds_received == 1)
        assert harness.node.intake.points_received == 95 and harness.node.intake.clouds_rejected == 0


def test_clouds_with_a_time_field_are_deskewed_only_when_the_parameter_says_so(ros_context):
    world = street_scene(4)
    for time_field, keyframes, expected in (("auto", 2, {"no_motion_yet": 2, "deskewed": 2}), ("none", 4, {})):
        with running_registrar(ros_context, {**FPFH, "odometry_topic": "odom", "scan.time_field": time_field}) as h:
            for k in range(4):  # the first two have no two steps before them
                T_odom_base = from_xyz_rpy(2.0 * k, 0.0, 0.0, 0.0, 0.0, 0.05 * k)
                points = scan(world, T_odom_base, 30.0, seed=k)
                times = np.linspace(0.0, 0.099, len(points))
                h.send_scan(points, START_STAMP + 0.1 * k, T_odom_base=T_odom_base, point_times=times)
            assert wait_for(lambda: h.node.pipeline.keyframes.next_id == keyframes)  # noqa: B023 - waited for at once
            counts = h.node.pipeline.stats.as_dict()["counts"]
            assert {key: counts[key] for key in ("deskewed", "no_motion_yet") if key in counts} == expected
            assert ("time_field" in h.node.intake.warned) == (time_field == "none")  # the hint to turn it on


def test_scans_without_odometry_are_held_then_dropped_and_counted(ros_context):
    with running_registrar(ros_context, {**FPFH, "odometry_topic": "odom", "odometry.hold_time": 0.5}) as harness:
        points = np.random.default_rng(2).uniform(-20, 20, (3000, 3))
        for t in (0.0, 1.0, 2.0):  # no odometry at all: each newer scan shows the older one waited too long
            harness.send_scan(points, START_STAMP + t)
        assert wait_for(lambda: harness.node.pipeline.stats.dropped["no_odometry"] == 2)
        assert harness.node.pipeline.keyframes.next_id == 0


def test_without_an_odometry_topic_kiss_icp_tracks_the_drive(ros_context):
    scans, truth, _, times = revisit_drive(count=25)
    with running_registrar(ros_context, {**FPFH, "odometry.kiss_icp_max_range": 60.0}) as harness:
        for points, t in zip(scans, times):
            harness.send_scan(points, START_STAMP + t)
        assert wait_for(
            lambda: (
                harness.node.pipeline.keyframes.stamps.size
                and harness.node.pipeline.keyframes.stamps[-1] > START_STAMP + times[-2]
            )
        )
        keyframes = harness.node.pipeline.keyframes
        last = int(np.argmin(np.abs(times + START_STAMP - keyframes.stamps[-1])))
        assert keyframes.next_id > 10
        assert np.linalg.norm(keyframes.poses[-1][:3, 3] - truth[last][:3, 3]) < 0.5
        assert not harness.node.pipeline.stats.odometry_breaks  # no false alarm on a drive without gaps


def test_kiss_icp_losing_its_track_is_said_on_stats_and_leaves_no_edge_across(ros_context):
    # Scans 12-17 never reach the odometry (shed or lost on the way): ~/stats must say the track broke there, and
    # the pose graph must start a new segment at scan 18 rather than join it to scan 11 by the broken step.
    scans, _, _, times = revisit_drive(count=30)
    with running_registrar(ros_context, {**FPFH, "odometry.kiss_icp_max_range": 60.0}) as harness:
        for i, (points, t) in enumerate(zip(scans, times)):
            if not 12 <= i < 18:
                harness.send_scan(points, START_STAMP + t)
        pipeline = harness.node.pipeline

        def breaks():
            stats = harness.received["stats"]
            return stats and json.loads(stats[-1].data)["odometry_breaks"]

        assert wait_for(lambda: breaks() == {"scan_gap": 1})
        first = pipeline.session_starts[1]
        assert abs(pipeline.keyframes.stamps[first] - (START_STAMP + times[18])) < 1e-4
        assert pipeline.pose_graph.edge(first) is None
        assert all(pipeline.pose_graph.edge(i) is not None for i in range(1, len(pipeline.pose_graph)) if i != first)


def test_frames_and_tf_follow_the_parameters(ros_context):
    world = street_scene(seed=1)
    parameters = {
        **FPFH,
        "odometry_topic": "odom",
        "map_frame": "world",
        "odom_frame": "odom",
        "transform_tolerance": 0.5,
    }
    with running_registrar(ros_context, parameters) as harness:
        harness.send_scan(scan(world, from_xyz_rpy(0, 0, 1.7, 0, 0, 0), 30.0), START_STAMP, T_odom_base=np.eye(4))
        assert wait_for(lambda: harness.received["tf"])
        transform = harness.received["tf"][0].transforms[0]
        assert (transform.header.frame_id, transform.child_frame_id) == ("world", "odom")
        assert transform.header.stamp.sec == int(START_STAMP) and transform.header.stamp.nanosec == 500_000_000
        (result,) = harness.node.set_parameters([Parameter("publish_tf", value=False)])
        assert result.successful
        count = len(harness.received["tf"])
        harness.send_scan(np.random.default_rng(3).uniform(-20, 20, (3000, 3)), START_STAMP + 1, T_odom_base=np.eye(4))
        assert not wait_for(lambda: len(harness.received["tf"]) > count, 1.0)


def test_use_sim_time_stamps_the_outputs_with_the_bag_clock(ros_context):
    from rosgraph_msgs.msg import Clock

    with running_registrar(
        ros_context, {**FPFH, "odometry_topic": "odom", "use_sim_time": True, "publish_period_s": 0.1}
    ) as harness:
        clock = harness.probe.create_publisher(Clock, "/clock", 10)
        assert wait_for(lambda: clock.get_subscription_count() >= 1)
        clock.publish(Clock(clock=seconds_to_time(500.25)))
        assert wait_for(lambda: harness.node.get_clock().now().nanoseconds == 500_250_000_000)
        harness.send_scan(np.random.default_rng(4).uniform(-20, 20, (3000, 3)), START_STAMP, T_odom_base=np.eye(4))
        assert wait_for(lambda: harness.received["path"])
        path = harness.received["path"][-1]
        assert (path.header.stamp.sec, path.header.stamp.nanosec) == (500, 250_000_000)
        assert path.poses[0].header.stamp.sec == int(START_STAMP)  # keyframes keep their scan stamps
