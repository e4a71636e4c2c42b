"""Evaluation against ground truth: the pieces on constructed cases, then the numbers of a replay of a
generated KITTI sequence converted by kitti_to_bag.py, cross-checked with predator_ros.data.pairs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from replay_fixtures import LOOP_SETTINGS, revisit_bag
from rosbags.highlevel import AnyReader

from predator_ros.bags.typestore import kilted_typestore
from predator_ros.data.pairs import VoxelizedScans, loop_pairs
from predator_ros.evaluation import Drift, DriftingOdometry, LoopRecord, ate_rmse
from predator_ros.evaluation.loops import (
    REVISIT_MAX_DISTANCE,
    REVISIT_MIN_PATH_RATIO,
    REVISIT_MIN_TRAVEL,
    Revisits,
    check_loops,
    ground_truth_revisits,
    group_events,
    method_metrics,
)
from predator_ros.evaluation.records import KeyframeSet
from predator_ros.geometry.transforms import from_xyz_rpy, invert, transform_points, yaw_of
from predator_ros.mapping.config import LoopConfig
from predator_ros.messages.decode import pointcloud2_to_array, pose_to_matrix
from predator_ros.messages.stamps import time_to_seconds
from predator_ros.replay.command import main


def test_ate_ignores_a_rigid_offset_and_measures_scale_error():
    rng = np.random.default_rng(0)
    truth = np.cumsum(rng.normal(0, 1, (200, 3)), axis=0)
    moved = transform_points(from_xyz_rpy(5, -3, 1, 0.1, -0.2, 1.3), truth)
    assert ate_rmse(moved, truth) < 1e-9
    centre = truth.mean(axis=0)
    scaled = centre + 1.1 * (truth - centre)  # the best rigid alignment cannot undo a scale error
    expected = 0.1 * np.sqrt(np.mean(np.sum((truth - centre) ** 2, axis=1)))
    assert ate_rmse(scaled, truth) == pytest.approx(expected, rel=1e-6)


def test_drifting_odometry_grows_with_the_distance_driven():
    truth = [from_xyz_rpy(float(i), 0, 0, 0, 0, 0) for i in range(101)]  # 100 m straight ahead
    exact = DriftingOdometry(Drift(0.0, 0.0))
    assert all(np.allclose(exact.step(T), T) for T in truth)
    scaled, turned = DriftingOdometry(Drift(0.02, 0.0)), DriftingOdometry(Drift(0.0, 0.05))
    last_scaled = [scaled.step(T) for T in truth][-1]
    last_turned = [turned.step(T) for T in truth][-1]
    assert last_scaled[:3, 3] == pytest.approx([102.0, 0.0, 0.0])
    assert np.degrees(yaw_of(last_turned)) == pytest.approx(5.0)


def test_precision_recall_and_revisit_events_on_constructed_loops():
    poses = np.stack([from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0) for i in range(40)])
    pairs = [(5, 0), (6, 1), (29, 18)]  # two passes: (5, 0) and (6, 1) are one event, (29, 18) another
    events = group_events(pairs)
    assert events == [[(5, 0), (6, 1)], [(29, 18)]]
    revisits = Revisits(dict(zip(pairs, (0.3, 0.25, 0.5))), events)

    def record(source, target, accepted, error_m=0.0):
        T = invert(poses[target]) @ poses[source] @ from_xyz_rpy(error_m, 0, 0, 0, 0, 0)
        return LoopRecord("m", source, target, 0.0, 0.0, T, accepted, "", time_s=0.5)

    records = [record(5, 0, True), record(6, 1, True, error_m=3.0), record(29, 18, False), record(7, 2, True)]
    checks = check_loops(records, poses, revisits)
    assert [c.correct for c in checks] == [True, False, True, True]
    assert [c.revisit for c in checks] == [True, True, True, False]
    assert checks[1].rte == pytest.approx(3.0)
    metrics = method_metrics(checks, revisits)
    assert metrics["accepted"] == 3 and metrics["correct"] == 2 and metrics["false_positives"] == 1
    assert metrics["precision"] == pytest.approx(2 / 3)
    assert metrics["verified_revisits"] == 3 and metrics["recall"] == pytest.approx(1 / 3)
    assert (metrics["revisit_events_found"], metrics["revisit_events_verified"], metrics["revisit_events"]) == (1, 2, 2)
    assert metrics["lowest_overlap_found"] == 0.3


def replay(tmp_path, *args) -> dict:
    out = tmp_path / "out"
    assert (
        main(
            [
                str(revisit_bag()),
                "--out",
                str(out),
                "--method",
                "icp",
                "--no-progress",
                "--no-plots",
                *LOOP_SETTINGS,
                *args,
            ]
        )
        == 0
    )
    return json.loads((out / "summary.json").read_text())


def bag_scans_and_truth():
    clouds, truth = {}, {}
    with AnyReader([revisit_bag()], default_typestore=kilted_typestore()) as reader:
        wanted = [c for c in reader.connections if c.topic in ("/velodyne_points", "/kitti/ground_truth")]
        for connection, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp = round(time_to_seconds(msg.header.stamp), 6)
            if connection.topic == "/velodyne_points":
                clouds[stamp] = pointcloud2_to_array(msg)
            else:
                truth[stamp] = pose_to_matrix(msg.pose.pose)
    return clouds, truth


def test_with_exact_odometry_every_accepted_loop_is_right_and_odometry_has_no_error(tmp_path):
    summary = replay(tmp_path, "--drift", "0,0")
    evaluation = summary["evaluation"]
    assert evaluation["ate"]["odometry_rmse_m"] < 1e-6
    accepted = [loop for loop in summary["loops"] if loop["accepted"]]
    assert accepted and all(loop["correct"] and loop["rte_m"] < 0.5 for loop in accepted)
    assert all(loop["hypothesis"] == "from_prior" for loop in accepted)  # ICP alone: judged as started at the prior
    metrics = evaluation["methods"]["icp"]
    assert metrics["precision"] == 1.0 and metrics["revisit_events_found"] == 1


def test_revisits_precision_and_ate_of_a_drifting_replay(tmp_path):
    summary = replay(tmp_path)  # default drift: 2 % scale, 0.02 deg/m heading
    evaluation = summary["evaluation"]
    # Ground-truth revisits, recomputed with predator_ros.data.pairs on the keyframes of the run (whole clouds;
    # the evaluation estimates each overlap on a sample of the source, so borderline pairs may differ).
    clouds, truth = bag_scans_and_truth()
    stamps = sorted(
        {round(loop["source_stamp"], 6) for loop in summary["loops"]}
        | {round(loop["target_stamp"], 6) for loop in summary["loops"]}
    )
    assert stamps, "the replay verified no candidate"
    keyframe_stamps = [round(s, 6) for s in _keyframe_stamps(tmp_path / "out")]
    poses = np.stack([truth[s] for s in keyframe_stamps])
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))])
    candidates = [
        p
        for p in loop_pairs(
            poses, np.array(keyframe_stamps), REVISIT_MAX_DISTANCE, 0.0, REVISIT_MIN_TRAVEL, max_per_scan=len(poses)
        )
        if travelled[p.source] - travelled[p.target]
        >= REVISIT_MIN_PATH_RATIO * np.linalg.norm(poses[p.source, :3, 3] - poses[p.target, :3, 3])
    ]
    scans = VoxelizedScans(lambda k: clouds[keyframe_stamps[k]], voxel_size=summary["config"]["keyframe"]["voxel_size"])
    expected = sum(scans.overlap(p.source, p.target, p.T_target_source) >= 0.1 for p in candidates)
    assert expected > 0 and abs(evaluation["revisit_pairs"] - expected) <= max(2, 0.05 * expected)
    assert len(evaluation["revisit_events"]) == 1  # the drive passes its start once, the other way round
    metrics = evaluation["methods"]["icp"]
    assert metrics["accepted"] >= 1 and metrics["precision"] == 1.0
    assert evaluation["ate"]["corrected_rmse_m"] < evaluation["ate"]["odometry_rmse_m"]
    assert evaluation["ate"]["odometry_rmse_m"] > 0.1


def test_two_keyframes_of_one_pass_along_a_straight_road_are_no_revisit():
    """50 m apart along the path and in space, with most of the view shared: the same pass, not a revisit;
    the same two places reached again after a U-turn are one."""
    rng = np.random.default_rng(4)
    world = np.column_stack(
        [rng.uniform(-20, 260, 40000), rng.choice([-12.0, 12.0], 40000), rng.uniform(0, 8, 40000)]
    )  # two long walls beside the road
    out = [from_xyz_rpy(x, 0, 0, 0, 0, 0) for x in np.arange(0.0, 101.0, 5.0)]
    back = [from_xyz_rpy(x, 0, 0, 0, 0, np.pi) for x in np.arange(100.0, -1.0, -5.0)]

    def revisits(poses):
        T = np.stack(poses)
        clouds = [transform_points(invert(pose), world[np.linalg.norm(world - pose[:3, 3], axis=1) < 60]) for pose in T]
        return ground_truth_revisits(KeyframeSet(np.arange(len(T), dtype=float), T, T, clouds, 0.3), T)

    assert revisits(out).overlaps == {}
    found = revisits(out + back)
    assert found.overlaps and all(source > len(out) for source, _ in found.overlaps)


def test_ground_truth_revisits_do_not_depend_on_the_loop_config(tmp_path):
    normal = replay(tmp_path / "normal")["evaluation"]
    blind = replay(tmp_path / "blind", "--set", "loop.min_travel=100000")["evaluation"]  # no candidate at all
    assert blind["revisit_pairs"] == normal["revisit_pairs"] > 0
    assert blind["methods"]["icp"]["verified"] == 0
    assert (blind["methods"]["icp"]["revisit_events_found"], blind["methods"]["icp"]["revisit_events"]) == (0, 1)


def test_the_defaults_find_the_revisit_of_a_short_block_drive(tmp_path):
    # The drive is back at its start after 100 m and 10 s: no loop setting changed, PREDATOR verifies.
    out = tmp_path / "out"
    assert main([str(revisit_bag()), "--out", str(out), "--method", "predator", "--no-progress", "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["loop"] == LoopConfig().__dict__
    metrics = summary["evaluation"]["methods"]["predator"]
    assert (metrics["revisit_events_found"], metrics["revisit_events"]) == (1, 1)
    assert metrics["false_positives"] == 0


def _keyframe_stamps(out):
    with AnyReader([out / "replay"]) as reader:
        connection = next(c for c in reader.connections if c.topic == "/registrar/path")
        *_, (_, _, raw) = reader.messages(connections=[connection])
        return [time_to_seconds(p.header.stamp) for p in reader.deserialize(raw, connection.msgtype).poses]
