"""Evaluation of a replay against ground truth, summary.json content and the printed table."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from predator_ros.evaluation.loops import LoopCheck, Revisits, check_loops, ground_truth_revisits, method_metrics
from predator_ros.evaluation.records import KeyframeSet, LoopRecord
from predator_ros.evaluation.trajectory import ate_rmse


@dataclass
class Evaluation:
    T_world_base: np.ndarray  # ground truth of each keyframe, NaN where unknown
    revisits: Revisits
    checks: dict[str, list[LoopCheck]]  # by method
    metrics: dict[str, dict]
    ate: dict

    def as_dict(self) -> dict:
        events = []
        for event in self.revisits.events:
            overlaps = [self.revisits.overlaps[pair] for pair in event]
            sources, targets = [s for s, _ in event], [t for _, t in event]
            closest = min(
                float(np.linalg.norm(self.T_world_base[a, :3, 3] - self.T_world_base[b, :3, 3])) for a, b in event
            )
            events.append(
                {
                    "source_ids": [min(sources), max(sources)],
                    "target_ids": [min(targets), max(targets)],
                    "pairs": len(event),
                    "closest_m": closest,
                    "overlap_min": min(overlaps),
                    "overlap_median": float(np.median(overlaps)),
                    "overlap_max": max(overlaps),
                }
            )
        return {
            "keyframes_with_ground_truth": int(np.isfinite(self.T_world_base[:, 0, 3]).sum()),
            "revisit_pairs": len(self.revisits.overlaps),
            "revisit_events": events,
            "methods": self.metrics,
            "ate": self.ate,
        }


def evaluate(keyframes: KeyframeSet, runs: dict[str, list[LoopRecord]], T_world_base: np.ndarray) -> Evaluation:
    """Judge every method's verified pairs and the trajectory of `keyframes` against the ground truth of each
    keyframe, `T_world_base` (N, 4, 4; NaN where unknown, e.g. `Trajectory.poses_at(keyframes.stamps)`)."""
    revisits = ground_truth_revisits(keyframes, T_world_base)
    checks = {name: check_loops(records, T_world_base, revisits) for name, records in runs.items()}
    metrics = {name: method_metrics(method_checks, revisits) for name, method_checks in checks.items()}
    truth = T_world_base[:, :3, 3]
    ate = {
        "odometry_rmse_m": ate_rmse(keyframes.T_odom_base[:, :3, 3], truth),
        "corrected_rmse_m": ate_rmse(keyframes.T_map_base[:, :3, 3], truth),
        "keyframes": len(keyframes),
    }
    return Evaluation(T_world_base, revisits, checks, metrics, ate)


def jsonable(value):
    """`value` with numpy types as Python ones and non-finite floats as None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value


def write_json(path: Path, summary: dict) -> Path:
    path.write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    return path


def _cell(value, spec: str) -> str:
    return "-" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)


def table(methods: dict[str, dict], primary: str, ate: dict | None = None, sessions: dict | None = None) -> str:
    """Fixed-width table of method metrics (rows) as printed after a replay; `primary` is starred. `sessions`:
    a multi-session run's evaluation (SessionsEvaluation.as_dict, and `new`: the new session's index), whose
    inter-session loops get rows of their own and whose ATE is given per session and of the merged map."""
    between = sessions["inter_session"]["methods"] if sessions else {}
    rows_of = {
        **{(name, ""): m for name, m in methods.items()},
        **{(name, "between sessions"): m for name, m in between.items()},
    }
    with_truth = any("precision" in m for m in rows_of.values())
    columns = [("verified", "d"), ("accepted", "d")]
    if with_truth:
        columns += [
            ("correct", "d"),
            ("precision", ".2f"),
            ("recall", ".2f"),
            ("revisits", ""),
            ("lowest_overlap_found", ".2f"),
            ("median_rte_m", ".2f"),
            ("median_rre_deg", ".2f"),
        ]
    columns += [("median_time_s", ".2f")]
    headers = {
        "revisits": "revisits found",
        "lowest_overlap_found": "lowest overlap",
        "median_rte_m": "RTE m",
        "median_rre_deg": "RRE deg",
        "median_time_s": "s/pair",
    }
    rows = [["method"] + [headers.get(name, name) for name, _ in columns]]
    for (name, loops), metrics in rows_of.items():
        if sessions:
            loops = loops or f"within session {sessions['new']}"
        cells = [f"{name}{' *' if name == primary else ''}{f' ({loops})' if loops else ''}"]
        for column, spec in columns:
            if column == "revisits":
                known = "revisit_events" in metrics
                cells.append(f"{metrics['revisit_events_found']}/{metrics['revisit_events']}" if known else "-")
            else:
                cells.append(_cell(metrics.get(column), spec))
        rows.append(cells)
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(row, widths)))
        for row in rows
    ]
    lines.insert(1, "-" * len(lines[0]))
    lines.append("* drives the pose graph; the others verify the same candidates")
    if sessions:
        lines.extend(_session_lines(sessions))
    elif ate is not None:
        lines.append(
            f"ATE RMSE over {ate['keyframes']} keyframes: odometry {_cell(ate['odometry_rmse_m'], '.2f')} m "
            f"-> loop-corrected {_cell(ate['corrected_rmse_m'], '.2f')} m"
        )
    return "\n".join(lines)


def _session_lines(sessions: dict) -> list[str]:
    """The ATE of each session (its own ground truth, its own alignment), of the merged map, and T_map_odom."""
    lines = []
    for row in sessions["ate"]["sessions"]:
        if not row["with_ground_truth"]:
            lines.append(f"session {row['session']} ({row['keyframes']} keyframes): no ground truth")
            continue
        lines.append(
            f"ATE RMSE of session {row['session']} over {row['with_ground_truth']} keyframes: {row['before']} "
            f"{_cell(row['before_rmse_m'], '.2f')} m -> merged {_cell(row['after_rmse_m'], '.2f')} m"
        )
    merged = sessions["ate"]["merged"]
    if all(row["with_ground_truth"] for row in sessions["ate"]["sessions"]):
        lines.append(
            f"ATE RMSE of the merged map over {merged['keyframes']} keyframes (one alignment): "
            f"{_cell(merged['rmse_m'], '.2f')} m"
        )
    else:
        lines.append("loops between sessions and the merged map not judged: a session has no ground truth")
    error = sessions["T_map_odom_error"]
    if error is not None:
        lines.append(
            f"T_map_odom of session {sessions['new']}: {error['translation_m']:.2f} m / "
            f"{error['rotation_deg']:.2f} deg from the truth"
        )
    return lines
