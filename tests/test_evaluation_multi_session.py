"""The multi-session benchmark's judgement (evaluation.sessions.evaluate_inter_session): true inter-session
revisits are the ground-truth revisits (>= 10 % overlap, >= 50 m along the drive) from session 1 to session 0
of a merged map, grouped into events; an accepted inter-session loop closes its event when correct and is a
false loop otherwise."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from predator_ros.data.synthetic import STYLES, plan_drive
from predator_ros.evaluation import KeyframeSet, LoopRecord
from predator_ros.evaluation.sessions import evaluate_inter_session, inter_session_revisits
from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.mapping import LoopClosurePipeline, MappingConfig

SPLIT = 60  # scans before it are session 0
NEW_ODOM = from_xyz_rpy(30.0, -20.0, 0.0, 0.0, 0.0, np.radians(50))  # session 1's odometry frame in the world


def never_verified(source, target, init):
    raise AssertionError("nothing is verified here")


@pytest.fixture(scope="module")
def merged(tmp_path_factory):
    """A drive past its start again after 100 m the other way (scans 106-124 revisit 0-14), split at SPLIT
    into two sessions of one saved map; and the ground truth by stamp."""
    drive = plan_drive(
        5, 125, replace(STYLES["grid"], cells=(2, 2), block=(60.0, 75.0)), 16, scan_spacing=1.0, min_revisits=1
    )
    pipeline = LoopClosurePipeline(MappingConfig(), never_verified)
    for i in range(0, 125, 4):
        if i >= SPLIT and pipeline.session_starts == [0]:
            pipeline.start_session()
        T_odom_base = drive.poses[i] if i < SPLIT else invert(NEW_ODOM) @ drive.poses[i]
        pipeline.process_scan(float(drive.times[i]), drive.scan(i)[:, :3], T_odom_base)
    directory = pipeline.save(tmp_path_factory.mktemp("merged"))
    times = np.asarray(drive.times)

    def truth(stamps):
        return drive.poses[np.abs(np.asarray(stamps)[:, None] - times[None, :]).argmin(axis=1)]

    return directory, pipeline.session_starts[1], truth


def loop(source: int, target: int, T: np.ndarray, accepted: bool) -> dict:
    return LoopRecord("predator", source, target, 0.0, 0.0, T, accepted, "test").as_dict()


def test_revisits_are_inter_session_pairs_far_along_the_drive_grouped_in_events(merged):
    directory, start, truth = merged
    keyframes = KeyframeSet.from_pipeline(LoopClosurePipeline.load(directory, never_verified))
    revisits = inter_session_revisits(keyframes, truth(keyframes.stamps), start)
    assert revisits.events and all(source >= start > target for source, target in revisits.overlaps)
    assert all(overlap >= 0.1 for overlap in revisits.overlaps.values())
    assert (start, start - 1) not in revisits.overlaps  # the seam between the sessions: no revisit
    assert sum(len(event) for event in revisits.events) == len(revisits.overlaps)


def test_a_correct_loop_closes_its_event_and_a_wrong_one_is_false(merged):
    directory, start, truth = merged
    keyframes = KeyframeSet.from_pipeline(LoopClosurePipeline.load(directory, never_verified))
    T_world_base = truth(keyframes.stamps)
    revisits = inter_session_revisits(keyframes, T_world_base, start)
    (source, target), other = revisits.events[0][0], revisits.events[-1][-1]
    T_true = invert(T_world_base[target]) @ T_world_base[source]
    wrong = from_xyz_rpy(5.0, 0.0, 0.0, 0.0, 0.0, 0.0) @ invert(T_world_base[other[1]]) @ T_world_base[other[0]]
    summary = {
        "prior_map": {
            "sessions": [0, start],
            "merged_map": str(directory),
            "inter_session_loops": {
                "accepted": [loop(source, target, T_true, True), loop(*other, wrong, True)],
                "rejected": [loop(*other, T_true, False)],
            },
            "T_map_odom": (NEW_ODOM @ from_xyz_rpy(0.3, 0.0, 0.0, 0.0, 0.0, 0.0)).tolist(),
            "T_ground_truth_odom": NEW_ODOM.tolist(),
        }
    }
    result = evaluate_inter_session(summary, truth)
    assert result["events"] == len(revisits.events) and result["closed"] == 1
    assert result["accepted"] == 2 and result["rejected"] == 1 and result["correct"] == 1 and result["false"] == 1
    assert len(result["open_events"]) == len(revisits.events) - 1
    assert result["T_map_odom_error"] == pytest.approx([0.3, 0.0], abs=1e-6)
