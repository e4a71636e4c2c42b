"""Multi-session replay on the sample data: bags/sample_drive saved as a map, and the same area the other way
round (bags/sample_drive_reverse's drive, another start, its own odometry frame) merged into it. The second
bag is written here stamped from the same epoch as the first, as `predator-ros kitti-to-bag` writes drives:
every keyframe of one session shares its stamp range with the other's, so only an evaluation that judges each
session against its own ground truth gets them right."""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from predator_ros.bags import make_second_session
from predator_ros.bags.reader import BagInput
from predator_ros.evaluation import ate_rmse
from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline
from predator_ros.mapping.storage import load_ground_truth
from predator_ros.replay import command
from predator_ros.replay.reevaluate import reevaluate

ROOT = Path(__file__).resolve().parents[1]
FIRST, SECOND = ROOT / "bags" / "sample_drive", ROOT / "bags" / "sample_drive_reverse"
SETTINGS = ["--config", str(ROOT / "config" / "replay_sample.yaml"), "--no-progress"]


def ground_truth(bag: Path) -> dict[float, np.ndarray]:
    """{stamp: T_world_velodyne} of a bag's ground truth, each stamp exactly as in the bag."""
    reader = BagInput(bag, None, None, None, ("x", "y", "z"))
    try:
        return {m.stamp: m.T for m in reader.messages() if m.kind == "ground_truth"}
    finally:
        reader.close()


@lru_cache(maxsize=1)
def merged(tmp: Path) -> tuple[Path, dict, str, Path]:
    """Session 0: ground-truth poses, no loop search (a map); session 1 merged into it with exact odometry,
    so the true T_map_odom is the second bag's first ground-truth pose (it shares the first bag's frame).
    Returns the second run's outputs, summary and printed table, and the second bag."""
    second = tmp / "reverse_same_epoch"
    assert make_second_session.main(["--out", str(second), "--start-offset", "0"]) == 0
    assert (
        command.main(
            [
                str(FIRST),
                "--drift",
                "0,0",
                "--set",
                "loop.min_travel=1000000",
                "--set",
                "loop.place_recognition=none",
                "--save-map",
                str(tmp / "map"),
                "--out",
                str(tmp / "first"),
                "--no-plots",
                *SETTINGS,
            ]
        )
        == 0
    )
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = command.main(
            [str(second), "--drift", "0,0", "--prior-map", str(tmp / "map"), "--out", str(tmp / "second"), *SETTINGS]
        )
    assert code == 0
    return tmp / "second", json.loads((tmp / "second" / "summary.json").read_text()), printed.getvalue(), second


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return merged(tmp_path_factory.mktemp("multi_session"))


def table_row(table: str, label: str) -> list[str]:
    line = next(line for line in table.splitlines() if line.startswith(label))
    return line[len(label) :].split()


def test_the_two_bags_share_stamps(run):
    first, second = ground_truth(FIRST), ground_truth(run[3])
    assert min(second) == min(first) and max(second) < max(first)


def test_inter_session_loops_in_table_and_summary_agree_with_each_bags_own_ground_truth(run):
    """The check: a loop's true T_target_source from the first bag's pose at its target's stamp and the
    second bag's at its source's stamp; correct when RTE < 2 m and RRE < 5 deg."""
    _, summary, table, second = run
    prior = summary["prior_map"]
    truth_0, truth_1 = ground_truth(FIRST), ground_truth(second)
    loops = prior["inter_session_loops"]["accepted"] + prior["inter_session_loops"]["rejected"]
    assert loops and all(loop["source_id"] >= prior["sessions"][1] > loop["target_id"] for loop in loops)
    correct = []
    for loop in loops:
        T_true = invert(truth_0[loop["target_stamp"]]) @ truth_1[loop["source_stamp"]]
        error = invert(T_true) @ np.array(loop["T_target_source"])
        correct.append(bool(np.linalg.norm(error[:3, 3]) < 2.0 and rotation_angle_deg(error[:3, :3]) < 5.0))
        assert loop["correct"] == correct[-1], loop
    accepted = sum(loop["accepted"] for loop in loops)
    right = sum(c for c, loop in zip(correct, loops) if loop["accepted"])
    assert accepted >= 5 and right == accepted  # the sample's revisit is closed, with no false loop
    metrics = prior["evaluation"]["inter_session"]["methods"]["predator"]
    assert (metrics["verified"], metrics["accepted"], metrics["correct"]) == (len(loops), accepted, right)
    assert metrics["revisit_events_found"] == metrics["revisit_events"] >= 1
    cells = table_row(table, "predator * (between sessions)")
    assert cells[:3] == [str(len(loops)), str(accepted), str(right)]
    assert cells[5] == f"{metrics['revisit_events_found']}/{metrics['revisit_events']}"
    within = table_row(table, "predator * (within session 1)")
    assert within[:2] == [
        str(summary["methods"]["predator"]["verified"]),
        str(summary["methods"]["predator"]["accepted"]),
    ]


def test_each_session_ate_is_against_its_own_ground_truth(run):
    """ATE of each session's keyframes (trajectory_session<N>.txt) against its own bag's poses at their stamps,
    and of both together: the numbers the summary and the table give."""
    _, summary, table, second = run
    prior = summary["prior_map"]
    truths = (ground_truth(FIRST), ground_truth(second))
    rows = [np.loadtxt(path, ndmin=2) for path in prior["trajectories"]]
    positions = [r[:, 1:4] for r in rows]
    reference = [np.array([truth[stamp][:3, 3] for stamp in r[:, 0]]) for truth, r in zip(truths, rows)]
    sessions = prior["evaluation"]["ate"]["sessions"]
    for session, row in enumerate(sessions):
        expected = ate_rmse(positions[session], reference[session])
        assert row["after_rmse_m"] == pytest.approx(expected, abs=1e-3) and expected < 0.2
        assert f"ATE RMSE of session {session} over {len(rows[session])} keyframes" in table
    merged_expected = ate_rmse(np.concatenate(positions), np.concatenate(reference))
    assert prior["evaluation"]["ate"]["merged"]["rmse_m"] == pytest.approx(merged_expected, abs=1e-3)
    assert re.search(
        rf"merged map over {sum(map(len, rows))} keyframes \(one alignment\): {merged_expected:.2f} m", table
    )
    assert summary["evaluation"]["ate"]["corrected_rmse_m"] == pytest.approx(sessions[1]["after_rmse_m"])


def test_the_maps_keep_every_sessions_ground_truth(run):
    _, summary, _, second = run
    prior = summary["prior_map"]
    saved = load_ground_truth(Path(prior["directory"]))
    merged_truth = load_ground_truth(Path(prior["merged_map"]))
    assert len(saved) == prior["sessions"][1] and np.isfinite(merged_truth).all()
    assert np.allclose(merged_truth[: len(saved)], saved)
    stamps = np.loadtxt(prior["trajectories"][1], ndmin=2)[:, 0]
    truth_1 = ground_truth(second)
    assert np.allclose(merged_truth[len(saved) :], [truth_1[s] for s in stamps], atol=1e-6)


def test_second_session_with_an_unknown_start_is_merged_within_half_a_metre_and_a_degree(run):
    _, summary, table, _ = run
    prior = summary["prior_map"]
    assert prior["T_map_odom"] is not None, prior["inter_session_loops"]
    error = invert(np.array(prior["T_ground_truth_odom"])) @ np.array(prior["T_map_odom"])
    assert np.linalg.norm(error[:3, 3]) < 0.5 and rotation_angle_deg(error[:3, :3]) < 1.0
    judged = prior["evaluation"]["T_map_odom_error"]
    assert judged["translation_m"] < 0.5 and judged["rotation_deg"] < 1.0
    assert f"{judged['translation_m']:.2f} m / {judged['rotation_deg']:.2f} deg from the truth" in table
    # The odometry of the new session knew nothing of it: it started at identity, 87 m and 90 deg away.
    assert np.linalg.norm(np.array(prior["T_ground_truth_odom"])[:3, 3]) > 50.0
    accepted = prior["inter_session_loops"]["accepted"]
    assert accepted and all(loop["target_id"] < prior["sessions"][1] <= loop["source_id"] for loop in accepted)


def test_merged_map_loads_again_with_both_sessions_in_the_common_frame(run):
    out, summary, _, _ = run
    prior = summary["prior_map"]

    def never(*_):
        raise AssertionError("loading verifies nothing")

    pipeline = LoopClosurePipeline.load(prior["merged_map"], never)
    assert pipeline.session_starts == prior["sessions"]
    rows = [np.loadtxt(path, ndmin=2) for path in prior["trajectories"]]
    assert [len(r) for r in rows] == np.diff([*prior["sessions"], pipeline.keyframes.next_id]).tolist()
    positions = pipeline.positions()
    assert np.allclose(positions, np.concatenate([r[:, 1:4] for r in rows]), atol=0.05)
    assert np.allclose(pipeline.session_T_map_odom(1), prior["T_map_odom"], atol=0.05)
    assert (out / "sessions.png").stat().st_size > 10_000


def test_judging_the_run_again_keeps_to_the_new_sessions_own_ground_truth(run, tmp_path):
    out, summary, _, second = run
    copy = shutil.copytree(out, tmp_path / "again")
    again = reevaluate(copy, second)["evaluation"]
    assert again["keyframes_with_ground_truth"] == summary["evaluation"]["keyframes_with_ground_truth"]
    assert again["keyframes_with_ground_truth"] == len(np.loadtxt(summary["prior_map"]["trajectories"][1], ndmin=2))
    assert again["revisit_pairs"] == summary["evaluation"]["revisit_pairs"]


def test_missing_prior_map_is_a_usage_error(tmp_path):
    assert (
        command.main(
            [
                str(SECOND),
                "--prior-map",
                str(tmp_path / "nothing"),
                "--out",
                str(tmp_path / "out"),
                "--method",
                "icp",
                *SETTINGS,
            ]
        )
        == 2
    )
