"""Evaluation of a multi-session run (replay --prior-map): each session against its own ground truth.

Ground truth comes per keyframe: the bag's for the new session, looked up by its own stamps; for the sessions
of the prior map, what --save-map stored with them (mapping.storage.load_ground_truth). Keyframes are never
matched across sessions by stamp: two drives recorded from the same epoch share stamps. Judging the loops
between sessions, the merged map and T_map_odom needs both ground truths in one world frame (the halves of one
drive, or drives of one simulated world): the prior map's truth must be saved from such a bag.

- inter-session: ground-truth revisits from a new-session keyframe to an earlier session's one (the revisits
  of evaluation.loops over the merged keyframes), and the method metrics of the loops between sessions;
- ATE per session, each aligned on its own: before (the earlier sessions as loaded, the new one's odometry)
  and after the merge; and of the merged map, one alignment for every keyframe (a session merged at the wrong
  place shows only here);
- T_map_odom: the new session's odometry frame as estimated in the map, against the truth (the map frame's
  place in the world taken from the alignment of the earlier sessions' keyframes to their truth).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from predator_ros.evaluation.loops import (
    LoopCheck,
    Revisits,
    basic_metrics,
    check_loops,
    ground_truth_revisits,
    group_events,
    method_metrics,
)
from predator_ros.evaluation.records import LOOP_FIELDS, KeyframeSet, LoopRecord
from predator_ros.evaluation.trajectory import align_rigid, ate_rmse
from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline


def inter_session_revisits(keyframes: KeyframeSet, T_world_base: np.ndarray, start: int) -> Revisits:
    """The ground-truth revisits from a keyframe of the newest session (id >= start) to an earlier one's."""
    overlaps = {
        pair: overlap
        for pair, overlap in ground_truth_revisits(keyframes, T_world_base).overlaps.items()
        if pair[0] >= start > pair[1]
    }
    return Revisits(overlaps, group_events(list(overlaps)))


def _known(T: np.ndarray) -> np.ndarray:
    return np.isfinite(T[:, :3, 3]).all(axis=1)


@dataclass
class SessionsEvaluation:
    revisits: Revisits
    checks: dict[str, list[LoopCheck]]  # inter-session loops, by method; empty when they cannot be judged
    metrics: dict[str, dict]
    ate: list[dict]  # per session
    merged_ate: dict
    T_map_odom_error: tuple[float, float] | None  # m, deg

    def as_dict(self) -> dict:
        return {
            "inter_session": {"revisit_pairs": len(self.revisits.overlaps), "methods": self.metrics},
            "ate": {"sessions": self.ate, "merged": self.merged_ate},
            "T_map_odom_error": None
            if self.T_map_odom_error is None
            else {"translation_m": self.T_map_odom_error[0], "rotation_deg": self.T_map_odom_error[1]},
        }


def session_ate(keyframes: KeyframeSet, T_world_base: np.ndarray, starts: list[int], before: np.ndarray) -> list:
    """ATE of each session aligned on its own: `before` (N, 4, 4) and the merged T_map_base."""
    bounds = [*starts, len(keyframes)]
    rows = []
    for session, (first, end) in enumerate(zip(bounds[:-1], bounds[1:])):
        truth = T_world_base[first:end, :3, 3]
        rows.append(
            {
                "session": session,
                "keyframes": end - first,
                "with_ground_truth": int(_known(T_world_base[first:end]).sum()),
                "before": "odometry" if session == len(starts) - 1 else "as loaded",
                "before_rmse_m": ate_rmse(before[first:end, :3, 3], truth),
                "after_rmse_m": ate_rmse(keyframes.T_map_base[first:end, :3, 3], truth),
            }
        )
    return rows


def evaluate_sessions(
    keyframes: KeyframeSet,
    starts: list[int],
    T_world_base: np.ndarray,
    runs: dict[str, list[LoopRecord]],
    before: np.ndarray,
    T_map_odom: np.ndarray | None,
    T_world_odom: np.ndarray | None,
) -> SessionsEvaluation:
    """Judge the inter-session loops `runs` (by method), the sessions' ATE and T_map_odom; `T_world_base`
    (N, 4, 4): every keyframe's own session's ground truth, NaN where unknown; `before` (N, 4, 4): the earlier
    sessions as loaded and the new one in its odometry frame; `T_world_odom`: the new session's odometry frame
    in the world (None: taken from its first keyframe with ground truth)."""
    start = starts[-1]
    known = _known(T_world_base)
    revisits = inter_session_revisits(keyframes, T_world_base, start)
    checks = {name: check_loops(records, T_world_base, revisits) for name, records in runs.items()}
    if known[:start].any() and known[start:].any():
        metrics = {name: method_metrics(method_checks, revisits) for name, method_checks in checks.items()}
    else:  # a loop cannot be judged without the truth of both its keyframes
        checks, metrics = {}, {name: basic_metrics(records) for name, records in runs.items()}
    merged = {
        "keyframes": int(known.sum()),
        "rmse_m": ate_rmse(keyframes.T_map_base[:, :3, 3], T_world_base[:, :3, 3]),
    }
    error = None
    if T_world_odom is None and known[start:].any():
        first = start + int(np.argmax(known[start:]))
        T_world_odom = T_world_base[first] @ invert(keyframes.T_odom_base[first])
    if T_map_odom is not None and T_world_odom is not None and known[:start].sum() >= 3:
        T_world_map = align_rigid(
            keyframes.T_map_base[:start][known[:start], :3, 3], T_world_base[:start][known[:start], :3, 3]
        )
        T_error = invert(T_world_odom) @ T_world_map @ T_map_odom
        error = (float(np.linalg.norm(T_error[:3, 3])), rotation_angle_deg(T_error[:3, :3]))
    return SessionsEvaluation(
        revisits, checks, metrics, session_ate(keyframes, T_world_base, starts, before), merged, error
    )


def _loop_record(loop: dict) -> LoopRecord:
    fields = {name: float("nan") if loop[name] is None else loop[name] for name in LOOP_FIELDS}
    return LoopRecord("predator", **fields, T_target_source=np.array(loop["T_target_source"], dtype=float))


def _event_extent(event: list[tuple[int, int]]) -> dict:
    sources, targets = zip(*event)
    return {"source_ids": [min(sources), max(sources)], "target_ids": [min(targets), max(targets)], "pairs": len(event)}


def evaluate_inter_session(summary: dict, truth: Callable[[np.ndarray], np.ndarray]) -> dict:
    """The inter-session result of a --prior-map run's summary.json; `truth(stamps)`: T_world_base (N, 4, 4)."""
    prior = summary["prior_map"]
    start = prior["sessions"][1]
    keyframes = KeyframeSet.from_pipeline(LoopClosurePipeline.load(prior["merged_map"], verifier=None))
    T_world_base = truth(keyframes.stamps)
    revisits = inter_session_revisits(keyframes, T_world_base, start)
    loops = prior["inter_session_loops"]
    checks = check_loops([_loop_record(loop) for loop in loops["accepted"] + loops["rejected"]], T_world_base, revisits)
    metrics = method_metrics(checks, revisits)
    closed = {revisits.event_of(c.record.pair) for c in checks if c.revisit and c.record.accepted and c.correct}
    # an open event either had candidates PREDATOR rejected (verified) or none from place recognition
    verified = {revisits.event_of(c.record.pair) for c in checks if c.revisit}
    result = {
        "keyframes": [start, len(keyframes) - start],
        "revisit_pairs": len(revisits.overlaps),
        "events": metrics["revisit_events"],
        "closed": metrics["revisit_events_found"],
        "accepted": metrics["accepted"],
        "rejected": metrics["verified"] - metrics["accepted"],
        "correct": metrics["correct"],
        "false": metrics["false_positives"],
        "open_events": [
            _event_extent(event) | {"verified": index in verified}
            for index, event in enumerate(revisits.events)
            if index not in closed
        ],
        "T_map_odom_error": None,
    }
    if prior["T_map_odom"] is not None:
        error = invert(np.array(prior["T_ground_truth_odom"])) @ np.array(prior["T_map_odom"])
        result["T_map_odom_error"] = [float(np.linalg.norm(error[:3, 3])), rotation_angle_deg(error[:3, :3])]
    return result
