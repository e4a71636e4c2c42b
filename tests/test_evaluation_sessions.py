"""Multi-session evaluation: each session against its own ground truth, though both share their stamps."""

from __future__ import annotations

import numpy as np
import pytest

from predator_ros.evaluation import KeyframeSet, LoopRecord
from predator_ros.evaluation.sessions import evaluate_sessions
from predator_ros.evaluation.summary import table
from predator_ros.geometry.transforms import from_xyz_rpy, invert

T_WORLD_ODOM1 = from_xyz_rpy(40.0, 10.0, 0.0, 0.0, 0.0, np.radians(90.0))  # session 1's odometry frame


def two_sessions(T_map_odom_error: np.ndarray | None = None):
    """Session 0: 5 keyframes along x in the world (= its map frame); session 1: 5 keyframes along y, in its
    own odometry frame, stamped like session 0's. T_map_base of session 1 placed by the estimated T_map_odom."""
    truth_0 = [from_xyz_rpy(5.0 * i, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(5)]
    truth_1 = [from_xyz_rpy(40.0, 10.0 + 5.0 * i, 0.0, 0.0, 0.0, np.radians(90.0)) for i in range(5)]
    odom_1 = [invert(T_WORLD_ODOM1) @ T for T in truth_1]
    T_map_odom = T_WORLD_ODOM1 @ (np.eye(4) if T_map_odom_error is None else T_map_odom_error)
    T_odom_base = np.array(truth_0 + odom_1)
    T_map_base = np.array(truth_0 + [T_map_odom @ T for T in odom_1])
    stamps = np.tile(np.arange(5.0), 2)  # the same stamps in both sessions
    keyframes = KeyframeSet(stamps, T_odom_base, T_map_base, [None] * 10)
    return keyframes, np.array(truth_0 + truth_1), T_map_odom


def loop(source: int, target: int, T: np.ndarray) -> LoopRecord:
    return LoopRecord("predator", source, target, 0.0, 0.0, T, True, "accepted")


def test_inter_session_loops_are_judged_by_both_sessions_truth_and_the_merge_error_is_measured():
    keyframes, truth, T_map_odom = two_sessions(from_xyz_rpy(0.0, 3.0, 0.0, 0.0, 0.0, 0.0))
    right = invert(truth[2]) @ truth[7]
    wrong = from_xyz_rpy(4.0, 0.0, 0.0, 0.0, 0.0, 0.0) @ invert(truth[3]) @ truth[8]
    evaluation = evaluate_sessions(
        keyframes,
        [0, 5],
        truth,
        {"predator": [loop(7, 2, right), loop(8, 3, wrong)]},
        keyframes.T_odom_base,
        T_map_odom,
        None,
    )
    metrics = evaluation.metrics["predator"]
    assert (metrics["accepted"], metrics["correct"], metrics["false_positives"]) == (2, 1, 1)
    assert [c.correct for c in evaluation.checks["predator"]] == [True, False]
    sessions = evaluation.ate
    assert [row["with_ground_truth"] for row in sessions] == [5, 5]
    assert sessions[0]["after_rmse_m"] == pytest.approx(0.0, abs=1e-9)
    assert sessions[1]["after_rmse_m"] == pytest.approx(0.0, abs=1e-9)  # a shifted session is straight by itself
    assert evaluation.merged_ate["rmse_m"] > 1.0  # but merged 3 m off
    assert evaluation.T_map_odom_error == pytest.approx((3.0, 0.0), abs=1e-6)
    printed = table({}, "predator", None, {**evaluation.as_dict(), "new": 1})
    assert "predator * (between sessions)" in printed and "3.00 m / 0.00 deg from the truth" in printed


def test_a_map_without_ground_truth_gets_counts_not_a_verdict():
    keyframes, truth, T_map_odom = two_sessions()
    truth[:5] = np.nan  # a map saved by the node, or before ground truth was kept
    records = [loop(7, 2, np.eye(4))]
    evaluation = evaluate_sessions(
        keyframes, [0, 5], truth, {"predator": records}, keyframes.T_odom_base, T_map_odom, None
    )
    assert evaluation.checks == {} and "correct" not in evaluation.metrics["predator"]
    assert evaluation.metrics["predator"]["accepted"] == 1 and evaluation.T_map_odom_error is None
    printed = table({}, "predator", None, {**evaluation.as_dict(), "new": 1})
    assert "session 0 (5 keyframes): no ground truth" in printed and "not judged" in printed
