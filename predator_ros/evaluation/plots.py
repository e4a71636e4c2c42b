"""PNG plots of a replay (matplotlib, Agg backend): the trajectory from above before and after loop
correction with loop edges coloured by overlap, and one verified low-overlap pair coloured by score."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from predator_ros.evaluation.records import KeyframeSet, LoopRecord
from predator_ros.evaluation.trajectory import align_rigid

CMAP = "RdYlGn"  # red = low overlap, green = high


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def edge_label(loops: list[LoopRecord]) -> str:
    predicted = any(np.isfinite(loop.source_overlap) for loop in loops)
    return "predicted overlap (mean of both clouds)" if predicted else "fitness (method predicts no overlap)"


def plot_trajectory(
    path: Path, keyframes: KeyframeSet, loops: list[LoopRecord], T_world_base: np.ndarray | None = None, title: str = ""
) -> Path:
    """Two top views, odometry and loop-corrected keyframe positions, with accepted loop edges coloured
    by edge score (rejected ones thin grey) and the ground truth (aligned to each) where known."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2), sharex=True, sharey=True, layout="constrained")
    norm, accepted = Normalize(0.0, 1.0), [loop for loop in loops if loop.accepted]
    for ax, (name, T) in zip(
        axes, (("before: odometry", keyframes.T_odom_base), ("after: loop-corrected", keyframes.T_map_base))
    ):
        xy = T[:, :3, 3]
        if T_world_base is not None:
            truth = T_world_base[:, :3, 3]
            valid = np.isfinite(truth).all(axis=1)
            if valid.sum() >= 3:
                A = align_rigid(truth[valid], xy[valid])
                shown = truth[valid] @ A[:3, :3].T + A[:3, 3]
                ax.plot(shown[:, 0], shown[:, 1], color="0.6", lw=3, alpha=0.5, label="ground truth")
        ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1.2, label=name.split(": ")[1])
        ax.plot(xy[:1, 0], xy[:1, 1], "ko", ms=5, label="start")
        rejected = [loop for loop in loops if not loop.accepted]
        for edges, style in (
            (rejected, {"colors": "0.75", "linewidths": 0.5}),
            (accepted, {"cmap": CMAP, "norm": norm, "linewidths": 3.0}),
        ):
            if not edges:
                continue
            segments = [xy[[loop.source_id, loop.target_id], :2] for loop in edges]
            collection = LineCollection(segments, **style)
            if edges is accepted:
                collection.set_array(np.array([loop.edge_score for loop in edges]))
            ax.add_collection(collection)
        ax.set_title(f"{name} ({len(accepted)} loops accepted, {len(rejected)} rejected)")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y (m)")
    axes[0].legend(loc="best", fontsize=8)
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=CMAP)
    fig.colorbar(mappable, ax=axes, shrink=0.8, label="accepted loop edge: " + edge_label(loops))
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def point_overlap(points: np.ndarray, other: np.ndarray, tolerance: float) -> np.ndarray:
    """1 where a point has a neighbour of `other` within `tolerance`, else 0 (overlap after alignment)."""
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(other).query(points, distance_upper_bound=tolerance)
    return (distance <= tolerance).astype(float)


def plot_overlap_pair(
    path: Path,
    target_xyz: np.ndarray,
    target_scores: np.ndarray,
    source_xyz: np.ndarray,
    source_scores: np.ndarray,
    score_label: str,
    title: str = "",
    true_overlap: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    """Top views of a registered pair (source already aligned into the target frame): the target, the
    source, and both together, each point coloured by its overlap score; with `true_overlap` (target,
    source: 1 where the other cloud is near after alignment) a second row shows it beside the scores."""
    plt = _pyplot()
    rows = [(score_label, target_scores, source_scores)]
    if true_overlap is not None:
        rows.append(("overlap after alignment", *true_overlap))
    fig, axes = plt.subplots(
        len(rows), 3, figsize=(16, 5.6 * len(rows)), sharex=True, sharey=True, layout="constrained", squeeze=False
    )
    for row_axes, (label, target_values, source_values) in zip(axes, rows):
        panels = (
            ("target keyframe", [(target_xyz, target_values)]),
            ("source keyframe (aligned)", [(source_xyz, source_values)]),
            ("both", [(target_xyz, target_values), (source_xyz, source_values)]),
        )
        for ax, (name, clouds) in zip(row_axes, panels):
            for xyz, scores in clouds:
                order = np.argsort(scores)  # high scores drawn last, on top
                scatter = ax.scatter(
                    xyz[order, 0], xyz[order, 1], c=scores[order], s=0.6, cmap=CMAP, vmin=0.0, vmax=1.0, linewidths=0
                )
            ax.set_title(name)  # the colour bar of the row names what the colours are
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
        row_axes[0].set_ylabel("y (m)")
        fig.colorbar(scatter, ax=row_axes, shrink=0.8, label=label)
    both = np.vstack([target_xyz, source_xyz])[:, :2]  # frame the bulk of the points, not the far outliers
    low, high = np.percentile(both, 1, axis=0), np.percentile(both, 99, axis=0)
    axes[0, 0].set_xlim(low[0], high[0])
    axes[0, 0].set_ylim(low[1], high[1])
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
