"""Multi-session replay on the sample data: bags/sample_drive saved as a map, bags/sample_drive_reverse
(the same area the other way round, another start, its own odometry frame) merged into it."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline
from predator_ros.replay import command

ROOT = Path(__file__).resolve().parents[1]
FIRST, SECOND = ROOT / "bags" / "sample_drive", ROOT / "bags" / "sample_drive_reverse"
SETTINGS = ["--config", str(ROOT / "config" / "replay_sample.yaml"), "--no-progress"]


@lru_cache(maxsize=1)
def merged(tmp: Path) -> tuple[Path, dict]:
    """Session 0: ground-truth poses, no loop search (a map); session 1 merged into it with exact odometry,
    so the true T_map_odom is the second bag's first ground-truth pose (it shares the first bag's frame)."""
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
    assert (
        command.main(
            [str(SECOND), "--drift", "0,0", "--prior-map", str(tmp / "map"), "--out", str(tmp / "second"), *SETTINGS]
        )
        == 0
    )
    return tmp / "second", json.loads((tmp / "second" / "summary.json").read_text())


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return merged(tmp_path_factory.mktemp("multi_session"))


def test_second_session_with_an_unknown_start_is_merged_within_half_a_metre_and_a_degree(run):
    _, summary = run
    prior = summary["prior_map"]
    assert prior["T_map_odom"] is not None, prior["inter_session_loops"]
    error = invert(np.array(prior["T_ground_truth_odom"])) @ np.array(prior["T_map_odom"])
    assert np.linalg.norm(error[:3, 3]) < 0.5 and rotation_angle_deg(error[:3, :3]) < 1.0
    # The odometry of the new session knew nothing of it: it started at identity, 87 m and 90 deg away.
    assert np.linalg.norm(np.array(prior["T_ground_truth_odom"])[:3, 3]) > 50.0
    accepted = prior["inter_session_loops"]["accepted"]
    assert accepted and all(loop["target_id"] < prior["sessions"][1] <= loop["source_id"] for loop in accepted)


def test_merged_map_loads_again_with_both_sessions_in_the_common_frame(run):
    out, summary = run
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
