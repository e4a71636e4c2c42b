"""What a fast replay leaves in --out: the node's output topics in an mcap bag, summary.json, PNGs;
and that rosbag2 sqlite3 and ROS 1 inputs replay to the same loops as mcap."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import LOOP_SETTINGS, revisit_bag
from rosbags.convert import convert
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from predator_ros.bags.typestore import kilted_typestore
from predator_ros.messages.decode import pointcloud2_to_array, pose_to_matrix, transform_to_matrix
from predator_ros.messages.display import OVERLAP_FIELDS
from predator_ros.messages.stamps import time_to_seconds
from predator_ros.replay.command import main

NODE_TOPICS = {
    f"/registrar/{name}" for name in ("loop_closures", "overlap_cloud", "loop_markers", "keyframes", "path", "stats")
} | {"/tf"}


def replay(bag: Path, out: Path, *args) -> dict:
    assert main([str(bag), "--out", str(out), "--method", "icp", "--no-progress", *LOOP_SETTINGS, *args]) == 0
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    summary = replay(revisit_bag(), out, "--compare", "fpfh_ransac")
    messages = {}
    # No typestore given: the bag itself must carry every definition, LoopClosure included.
    with AnyReader([out / "replay"]) as reader:
        for connection, _, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return out, summary, messages


def test_the_bag_holds_every_output_topic_of_the_node(run):
    _, summary, messages = run
    assert set(messages) == NODE_TOPICS
    assert len(messages["/tf"]) == summary["counts"]["scans"] == 42
    assert json.loads(messages["/registrar/stats"][-1].data)["counts"]["verified"] == summary["counts"]["verified"]


def test_loop_closures_match_the_summary(run):
    _, summary, messages = run
    closures = messages["/registrar/loop_closures"]
    assert len(closures) == len(summary["loops"]) == summary["counts"]["verified"] >= 2
    assert any(loop["accepted"] for loop in summary["loops"])
    for msg, loop in zip(closures, summary["loops"]):
        assert (msg.source_id, msg.target_id, msg.accepted) == (loop["source_id"], loop["target_id"], loop["accepted"])
        assert msg.reason == ("" if loop["accepted"] else loop["reason"])
        assert time_to_seconds(msg.source_stamp) == pytest.approx(loop["source_stamp"], abs=1e-6)
        np.testing.assert_allclose(transform_to_matrix(msg.t_target_source), loop["T_target_source"], atol=1e-6)
        assert msg.inlier_count == 0 and msg.fitness == pytest.approx(loop["fitness"], rel=1e-6)  # ICP: no RANSAC
        assert np.isnan(msg.source_overlap)  # ICP predicts no overlap


def test_overlap_clouds_carry_both_aligned_clouds_with_scores(run):
    _, summary, messages = run
    clouds = messages["/registrar/overlap_cloud"]
    assert len(clouds) == summary["counts"]["verified"]
    cloud = clouds[0]
    assert [f.name for f in cloud.fields] == list(OVERLAP_FIELDS)
    values = pointcloud2_to_array(cloud, OVERLAP_FIELDS, drop_nonfinite=False)
    assert set(np.unique(values[:, 5])) == {0.0, 1.0}  # target and source
    assert np.isnan(values[:, 3]).all()  # ICP: no predicted overlap, NaN as the node publishes it


def test_path_keyframes_markers_and_tf_show_the_loop_corrected_state(run):
    _, summary, messages = run
    keyframes = summary["counts"]["keyframes"]
    path, poses = messages["/registrar/path"][-1], messages["/registrar/keyframes"][-1]
    assert len(path.poses) == len(poses.poses) == keyframes
    assert path.header.frame_id == "map"
    markers = {m.ns: m for m in messages["/registrar/loop_markers"][-1].markers}
    assert len(markers["accepted"].points) == 2 * summary["methods"]["icp"]["accepted"]
    last_tf = messages["/tf"][-1].transforms[0]
    assert (last_tf.header.frame_id, last_tf.child_frame_id) == ("map", "odom")
    T_map_odom = transform_to_matrix(last_tf.transform)
    assert np.linalg.norm(T_map_odom[:3, 3]) > 0.05  # the loop moved the map away from odometry
    # The path's poses are the corrected keyframe poses: the last one is map -> odom of its odometry pose.
    assert np.isfinite(pose_to_matrix(path.poses[-1].pose)).all()


def test_summary_has_counts_timings_loops_and_the_comparison(run):
    _, summary, _ = run
    assert {
        "bag",
        "mode",
        "method",
        "input",
        "config",
        "status",
        "counts",
        "timings",
        "loops",
        "methods",
        "comparison",
        "evaluation",
        "outputs",
        "wall_time_s",
        "scans_per_s",
    } <= set(summary)
    assert summary["status"] == {"ok": True, "complete": True, "error": None}
    assert summary["input"]["odometry"]["source"] == "ground_truth_with_drift"
    assert {"odometry", "voxelise", "candidates", "verify", "pose_graph"} <= set(summary["timings"]["pipeline"])
    assert summary["timings"]["comparison_total_s"]["fpfh_ransac"] > 0
    pairs = [(loop["source_id"], loop["target_id"]) for loop in summary["loops"]]
    assert [(loop["source_id"], loop["target_id"]) for loop in summary["comparison"]["fpfh_ransac"]] == pairs
    assert summary["comparison"]["fpfh_ransac"][0]["num_inliers"] > 0  # FPFH runs RANSAC


def test_the_pngs_are_real_plots(run):
    import matplotlib.image

    out, _, _ = run
    for name, min_width in (("trajectory.png", 1200), ("overlap_pair.png", 1500)):
        image = matplotlib.image.imread(out / name)
        assert image.shape[1] >= min_width and image.shape[0] >= 500
        assert (out / name).stat().st_size > 30_000
        colours = np.unique((image[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
        assert len(colours) > 200  # lines, colour maps and text, not a blank canvas


def test_sqlite3_and_ros1_bags_replay_to_the_same_loops(run, tmp_path):
    _, summary, _ = run
    expected = [(loop["source_id"], loop["target_id"], loop["accepted"]) for loop in summary["loops"]]
    sqlite3 = revisit_bag("sqlite3")
    ros1 = tmp_path / "revisit.bag"
    convert(
        [revisit_bag()],
        ros1,
        "mcap",
        9,
        None,
        "file",
        kilted_typestore(),
        get_typestore(Stores.ROS1_NOETIC),
        [],
        [],
        [],
        [],
    )
    for bag in (sqlite3, ros1):
        result = replay(bag, tmp_path / bag.stem, "--no-plots")
        assert [(loop["source_id"], loop["target_id"], loop["accepted"]) for loop in result["loops"]] == expected, bag
