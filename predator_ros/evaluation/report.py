"""The files a replay leaves in its --out directory besides the bag: summary.json and the PNGs.

summary.json (NaN is written as null):
  bag, mode, method, input{...}, status{ok, complete, error}, wall_time_s, scans_per_s,
  counts{scans_read, clouds_skipped{problem: n}, <pipeline counts>, rejected{check: n}, dropped{reason: n},
         evictions{what: n}},
  timings{pipeline{stage: {count, total_s, median_s, p95_s, max_s}}, registration_total_s{stage: s},
          comparison_total_s{method: s}},
  loops[ {source_id, target_id, source_stamp, target_stamp, accepted, reason, source_overlap, target_overlap,
          num_inliers, inlier_ratio, fitness, rmse, time_s, T_target_source, and with ground truth
          gt_overlap, revisit, rte_m, rre_deg, correct} ]  (every pair the primary method verified),
  methods{method: metrics}  (evaluation.loops.method_metrics with ground truth, else counts and times),
  comparison{method: [loops as above]} or null,
  evaluation{keyframes_with_ground_truth, revisit_pairs, revisit_events[...], methods{...}, ate{...}} or null,
  outputs{bag, summary, plots[]}
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from predator_ros.data.pairs import default_tolerance
from predator_ros.evaluation import plots
from predator_ros.evaluation.loops import basic_metrics
from predator_ros.evaluation.records import KeyframeSet, LoopRecord
from predator_ros.evaluation.summary import Evaluation, evaluate, table, write_json


def _loops(records: list[LoopRecord], evaluation: Evaluation | None, method: str) -> list[dict]:
    checks = evaluation.checks[method] if evaluation is not None else [None] * len(records)
    return [
        {**record.as_dict(), **(check.as_dict() if check is not None else {})} for record, check in zip(records, checks)
    ]


def _overlap_pair(pairs: dict[tuple[int, int], np.ndarray], records: list[LoopRecord], evaluation: Evaluation | None):
    """The accepted pair to plot: the correct revisit of lowest ground-truth overlap, else lowest score."""
    by_pair = {record.pair: record for record in records if record.accepted and record.pair in pairs}
    if evaluation is not None:
        correct = {
            c.record.pair: c.overlap
            for c in evaluation.checks[records[0].method]
            if c.correct and c.record.pair in by_pair and np.isfinite(c.overlap)
        }
        if correct:
            pair = min(correct, key=correct.get)
            return by_pair[pair], pairs[pair], correct[pair]
    if not by_pair:
        return None
    pair = min(by_pair, key=lambda p: by_pair[p].edge_score if np.isfinite(by_pair[p].edge_score) else np.inf)
    return by_pair[pair], pairs[pair], float("nan")


def plot_pair(path: Path, record: LoopRecord, columns: np.ndarray, gt_overlap: float, voxel_size: float) -> Path:
    target, source = columns[columns[:, 5] == 0], columns[columns[:, 5] == 1]
    target_scores, source_scores = target[:, 3], source[:, 3]
    label = f"predicted overlap score ({record.method})"
    tolerance = default_tolerance(voxel_size)
    aligned = (
        plots.point_overlap(target[:, :3], source[:, :3], tolerance),
        plots.point_overlap(source[:, :3], target[:, :3], tolerance),
    )
    true_overlap = aligned  # beside the predicted scores
    if not np.isfinite(np.concatenate([target_scores, source_scores])).any():
        (target_scores, source_scores), true_overlap = aligned, None
        label = f"overlap after alignment (neighbour within {tolerance:.2f} m)"
    truth = f", ground-truth overlap {gt_overlap:.0%}" if np.isfinite(gt_overlap) else ""
    title = (
        f"{record.method}: keyframe {record.source_id} -> {record.target_id} accepted, {record.num_inliers} "
        f"inliers, fitness {record.fitness:.2f}{truth}"
    )
    return plots.plot_overlap_pair(
        path, target[:, :3], target_scores, source[:, :3], source_scores, label, title, true_overlap
    )


def write_report(
    out: Path,
    header: dict,
    keyframes: KeyframeSet,
    loops: list[LoopRecord],
    comparison: dict[str, list[LoopRecord]],
    T_world_base: np.ndarray | None,
    counts: dict,
    timings: dict,
    pairs: dict[tuple[int, int], np.ndarray],
    make_plots: bool = True,
    sessions: dict | None = None,
) -> tuple[dict, str]:
    """Evaluate (when ground truth `T_world_base`, per keyframe, covers some keyframes), plot, and write
    summary.json; returns the summary and the printed table. `sessions`: a multi-session run's evaluation, for
    the table (evaluation.summary.table); `loops` are then those within the new session."""
    method = header["method"]
    runs = {method: loops, **comparison}
    evaluation = None
    if T_world_base is not None and np.isfinite(T_world_base[:, 0, 3]).any() and len(keyframes) >= 2:
        evaluation = evaluate(keyframes, runs, T_world_base)
    methods = evaluation.metrics if evaluation is not None else {name: basic_metrics(r) for name, r in runs.items()}
    written = []
    if make_plots and len(keyframes) >= 2:
        truth = evaluation.T_world_base if evaluation is not None else None
        written.append(
            plots.plot_trajectory(
                out / "trajectory.png", keyframes, loops, truth, f"{Path(header['bag']).name}: {method}"
            )
        )
        chosen = _overlap_pair(pairs, loops, evaluation) if loops else None
        if chosen is not None:
            written.append(plot_pair(out / "overlap_pair.png", *chosen, keyframes.voxel_size))
    summary = {
        **header,
        "counts": counts,
        "timings": timings,
        "loops": _loops(loops, evaluation, method),
        "methods": methods,
        "comparison": {name: _loops(r, evaluation, name) for name, r in comparison.items()} or None,
        "evaluation": evaluation.as_dict() if evaluation is not None else None,
    }
    summary["outputs"] = {
        **summary.get("outputs", {}),
        "summary": str(out / "summary.json"),
        "plots": [str(p) for p in written],
    }
    write_json(out / "summary.json", summary)
    return summary, table(methods, method, evaluation.ate if evaluation is not None else None, sessions)
