"""Relocalization in the node over loopback DDS, with the shipped PREDATOR weights: a node restarted on a
saved map with relocalization.on_start finds its first scan in the map (a scan outside it first: not
mapped) and continues in the old map frame although its odometry frame is a new one; ~/relocalize finds
a scan inside the map (pose within 0.5 m / 2 deg) and answers "not found" for one outside it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ros_node_harness import running_registrar, wait_for

from predator_ros.data.synthetic import plan_drive
from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline, MappingConfig
from predator_ros.messages.decode import transform_to_matrix
from predator_ros.ros.conversions import array_to_pointcloud2
from predator_ros_interfaces.srv import Relocalize

MAPPED = range(0, 70, 2)  # scans offered to the saved map (true poses); later scans revisit it the other way
FIRST, NEXT, QUERY = 99, 102, 110  # after the restart: its first two scans; a service query
NEW_ODOM = from_xyz_rpy(300.0, -200.0, 5.0, 0.0, 0.0, np.radians(120))  # the restarted odometry frame in the map


def never_verified(source, target, init):
    raise AssertionError("the saved map is only built here")


def close_to(T: np.ndarray, truth: np.ndarray) -> bool:
    error = invert(truth) @ T
    return bool(np.linalg.norm(error[:3, 3]) < 0.5 and rotation_angle_deg(error[:3, :3]) < 2.0)


@pytest.fixture(scope="module")
def drive():
    return plan_drive(4242, 200, "suburb", 32, 1.5, 1)


@pytest.fixture(scope="module")
def elsewhere():
    return plan_drive(777, 5, "grid", 32, 1.5, 0).scan(2)[:, :3]


@pytest.fixture(scope="module")
def restarted(drive, elsewhere, tmp_path_factory):
    """A registrar restarted on the saved map, after a scan outside the map and its first two scans inside."""
    import rclpy

    pipeline = LoopClosurePipeline(MappingConfig(), never_verified)
    for i in MAPPED:
        pipeline.process_scan(float(drive.times[i]), drive.scan(i)[:, :3], drive.poses[i])
    saved = pipeline.save(tmp_path_factory.mktemp("map"))
    context = rclpy.Context()
    rclpy.init(context=context)
    parameters = {
        "load_directory": str(saved),
        "relocalization.on_start": True,
        "odometry_topic": "odom",
        "reliability": "reliable",
        "report_period_s": 0.2,
    }
    try:
        with running_registrar(context, parameters) as harness:
            harness.relocalize = harness.probe.create_client(
                Relocalize, f"{harness.node.get_fully_qualified_name()}/relocalize"
            )
            harness.send_scan(elsewhere, 500.0, T_odom_base=np.eye(4), timeout_s=60)
            for stamp, i in ((501.0, FIRST), (502.0, NEXT)):
                harness.send_scan(drive.scan(i)[:, :3], stamp, T_odom_base=NEW_ODOM @ drive.poses[i], timeout_s=60)
            harness.mapped = pipeline.keyframes.next_id  # keyframes of the saved map (ids 0..mapped - 1)
            assert wait_for(lambda: harness.node.pipeline.keyframes.next_id == harness.mapped + 2, 30), (
                harness.node.summary()
            )
            yield harness
    finally:
        rclpy.try_shutdown(context=context)


def test_a_restarted_node_relocalizes_and_continues_in_the_old_map_frame(restarted, drive):
    node = restarted.node
    T_map_base = node.pipeline.positions(full=True)
    assert close_to(T_map_base[restarted.mapped], drive.poses[FIRST])  # the new keyframes lie where they are
    assert close_to(T_map_base[restarted.mapped + 1], drive.poses[NEXT])
    assert node.intake.rejected["not_relocalized"] == 1  # the scan outside the map was not mapped
    # map -> odom takes the new odometry to the map (compared where the robot is: 300 m away from the
    # new odometry origin, a 0.1 deg tilt alone moves that origin by 0.5 m)
    assert close_to(node.T_map_odom() @ NEW_ODOM @ drive.poses[NEXT], drive.poses[NEXT])
    assert wait_for(lambda: restarted.received["tf"])
    T_map_odom = transform_to_matrix(restarted.received["tf"][-1].transforms[0].transform)
    assert close_to(T_map_odom @ NEW_ODOM @ drive.poses[NEXT], drive.poses[NEXT])

    def latest_report():  # ~/stats come every 0.2 s: the first may predate the relocalization
        stats = restarted.received["stats"]
        return json.loads(stats[-1].data)["node"]["relocalization"] if stats else {}

    assert wait_for(lambda: latest_report().get("on_start") == "found"), latest_report()
    report = latest_report()
    assert report["start_attempts"] == 2
    assert close_to(np.array(report["start_T_map_base"]), drive.poses[FIRST])


def test_relocalize_finds_a_scan_inside_the_map(restarted, drive):
    request = Relocalize.Request(cloud=array_to_pointcloud2(drive.scan(QUERY)[:, :3]))
    response = restarted.call(restarted.relocalize, request)
    assert response.success and response.message.startswith("accepted: "), response.message
    assert close_to(transform_to_matrix(response.t_map_base), drive.poses[QUERY])
    assert response.keyframe_id < restarted.mapped + 2 and response.candidates_tried >= 1
    assert response.inlier_count >= 25 and 0 < response.inlier_ratio <= 1
    assert 0 < response.overlap_agreement <= 1 and 0 <= response.descriptor_distance <= 0.5
    latest = restarted.call(restarted.relocalize, Relocalize.Request(use_latest_scan=True))
    assert latest.success and close_to(transform_to_matrix(latest.t_map_base), drive.poses[NEXT]), latest.message


def test_relocalize_outside_the_map_is_not_found(restarted, elsewhere):
    response = restarted.call(restarted.relocalize, Relocalize.Request(cloud=array_to_pointcloud2(elsewhere)))
    assert not response.success and response.message.startswith("not found"), response.message
    assert transform_to_matrix(response.t_map_base) == pytest.approx(np.eye(4))
    bad = restarted.call(restarted.relocalize, Relocalize.Request(cloud=array_to_pointcloud2(np.zeros((0, 3)))))
    assert not bad.success and bad.message == "cloud: no finite point"
