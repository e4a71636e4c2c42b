"""The registrar end to end over loopback DDS: a generated drive with a low-overlap revisit (opposite
direction, 3.5-4 m to the side) plus drifting odometry goes in; an accepted LoopClosure within the
KITTI criteria, the map -> odom correction on /tf and the other outputs come out."""

from __future__ import annotations

import numpy as np
import pytest
from ros_node_harness import START_STAMP, revisit_drive, running_registrar, scan_index, wait_for

from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.messages.decode import pointcloud2_to_array, transform_to_matrix
from predator_ros.messages.display import OVERLAP_FIELDS
from predator_ros.messages.stamps import time_to_seconds
from predator_ros.registration import DEFAULT_WEIGHTS

KITTI_RTE_M, KITTI_RRE_DEG = 2.0, 5.0  # a registration counts as successful within these


@pytest.fixture(scope="module")
def drive():
    return revisit_drive()


def run_drive(ros_context, drive, method: str, timeout_s: float):
    """Feed the whole drive with odometry; return the harness's messages once the start was closed and
    a map -> odom correction after it was published (the node is gone by then)."""
    scans, truth, odometry, times = drive
    parameters = {
        "verification.method": method,
        "odometry_topic": "odom",
        "reliability": "reliable",
        "loop.min_time_gap": 5.0,
        "publish_period_s": 0.1,
    }
    with running_registrar(ros_context, parameters) as harness:
        for points, T_odom_base, t in zip(scans, odometry, times):
            harness.send_scan(points, START_STAMP + t, T_odom_base=T_odom_base)
        closed_start = lambda: any(m.accepted and closes_start(m) for m in harness.received["loop_closures"])  # noqa: E731
        assert wait_for(closed_start, timeout_s), [m.reason for m in harness.received["loop_closures"]]
        # A scan after the loop carries the correction on /tf (the drive's last pose again, 0.1 s later).
        harness.send_scan(scans[-1], START_STAMP + times[-1] + 0.1, T_odom_base=odometry[-1])
        assert wait_for(lambda: len(harness.received["tf"]) == len(scans) + 1 and harness.received["path"], 10)
        received = {name: list(messages) for name, messages in harness.received.items()}
        summary = harness.node.summary()
    return received, summary


def closes_start(loop) -> bool:
    """Whether a loop is the drive's revisit of its start, 100 m (10 s) back."""
    return time_to_seconds(loop.source_stamp) - time_to_seconds(loop.target_stamp) > 9.0


def transform_error(drive, loop) -> tuple[float, float]:
    _, truth, _, times = drive
    source = scan_index(times, time_to_seconds(loop.source_stamp))
    target = scan_index(times, time_to_seconds(loop.target_stamp))
    error = invert(invert(truth[target]) @ truth[source]) @ transform_to_matrix(loop.t_target_source)
    return float(np.linalg.norm(error[:3, 3])), rotation_angle_deg(error[:3, :3])


def check_outputs(drive, received, summary):
    _, truth, odometry, _ = drive
    loops = received["loop_closures"]
    accepted = [m for m in loops if m.accepted]
    assert accepted, summary
    for loop in accepted:  # every accepted loop is right: precision 1
        rte, rre = transform_error(drive, loop)
        assert rte < KITTI_RTE_M and rre < KITTI_RRE_DEG, (loop.source_id, loop.target_id, rte, rre)
        assert loop.reason == "" and loop.inlier_count > 0 and 0 < loop.fitness <= 1 and loop.rmse > 0
        assert loop.header.frame_id == "odom" and np.all(np.diag(np.reshape(loop.covariance, (6, 6))) > 0)
    assert any(closes_start(m) for m in accepted)  # other correct loops may close a crossing on the way
    assert all(m.reason.startswith("rejected: ") for m in loops if not m.accepted)

    # /tf: map -> odom, identity before the first loop, a correction towards the truth after it.
    transforms = [t for message in received["tf"] for t in message.transforms]
    assert {(t.header.frame_id, t.child_frame_id) for t in transforms} == {("map", "odom")}
    assert np.allclose(transform_to_matrix(transforms[0].transform), np.eye(4))
    T_map_odom = transform_to_matrix(transforms[-1].transform)
    odometry_error = np.linalg.norm(odometry[-1][:3, 3] - truth[-1][:3, 3])
    corrected_error = np.linalg.norm((T_map_odom @ odometry[-1])[:3, 3] - truth[-1][:3, 3])
    assert odometry_error > 1.0 and corrected_error < 0.5 * odometry_error, (odometry_error, corrected_error)

    # One overlap cloud per verified pair, both keyframes in the target frame.
    assert len(received["overlap_cloud"]) == len(loops)
    cloud = received["overlap_cloud"][-1]
    assert tuple(f.name for f in cloud.fields) == OVERLAP_FIELDS and cloud.header.frame_id == "velodyne"
    values = pointcloud2_to_array(cloud, OVERLAP_FIELDS, drop_nonfinite=False)
    assert set(np.unique(values[:, 5])) == {0.0, 1.0}
    # Markers: one accepted edge (two points) per accepted loop, in the map frame.
    markers = {m.ns: m for m in received["loop_markers"][-1].markers}
    assert len(markers["accepted"].points) == 2 * len(accepted) and markers["accepted"].header.frame_id == "map"
    # Keyframes and path: the same loop-corrected poses, one per keyframe.
    keyframes, path = received["keyframes"][-1], received["path"][-1]
    assert len(keyframes.poses) == len(path.poses) > 40 and path.header.frame_id == "map"
    return values


def test_fpfh_ransac_closes_the_low_overlap_revisit(ros_context, drive):
    received, summary = run_drive(ros_context, drive, "fpfh_ransac", timeout_s=120)
    values = check_outputs(drive, received, summary)
    assert np.isnan(values[:, 3:5]).all()  # a classical method predicts no overlap


def test_predator_closes_the_low_overlap_revisit(ros_context, drive):
    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip(f"no shipped weights yet: {DEFAULT_WEIGHTS} is missing (training has not run)")
    received, summary = run_drive(ros_context, drive, "predator", timeout_s=300)
    values = check_outputs(drive, received, summary)
    assert np.isfinite(values[:, 3:5]).all() and (values[:, 3:5] >= 0).all() and (values[:, 3:5] <= 1).all()
    assert all(0 <= m.source_overlap <= 1 for m in received["loop_closures"] if m.accepted)
