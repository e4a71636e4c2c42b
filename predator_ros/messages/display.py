"""What the outputs show of verified pairs, without ROS types: the node's messages (rclpy) and the
replay's output bag (rosbags) build their messages from these, so both draw the same thing.

Scores a method does not predict (the classical ones have no overlap head) are NaN; loop edges are
then coloured by fitness, the share of source points with a target neighbour after alignment, which
measures the same geometric overlap after the fact.
"""

from __future__ import annotations

import numpy as np

from predator_ros.geometry.transforms import transform_points
from predator_ros.mapping import LoopEvent

OVERLAP_FIELDS = ("x", "y", "z", "overlap", "matchability", "cloud")  # cloud: 0 target, 1 source
REJECTED_EDGES_SHOWN = 500  # the most recent rejected pairs drawn in ~/loop_markers


def _scores(values, count: int) -> np.ndarray:
    return np.full(count, np.nan) if values is None else np.asarray(values, dtype=float).reshape(count)


def overlap_columns(event: LoopEvent) -> np.ndarray | None:
    """(N, 6) OVERLAP_FIELDS rows of both clouds of a verified pair in the target keyframe frame, the
    source aligned by the estimated T_target_source; None when the verifier produced no result."""
    result = event.result
    if result is None or not np.all(np.isfinite(event.T_target_source)):
        return None
    parts = []
    for flag, points, overlap, matchability in (
        (0.0, result.target_points, result.target_overlap, result.target_matchability),
        (
            1.0,
            transform_points(event.T_target_source, np.asarray(result.source_points, dtype=float)),
            result.source_overlap,
            result.source_matchability,
        ),
    ):
        count = len(points)
        parts.append(
            np.column_stack([points, _scores(overlap, count), _scores(matchability, count), np.full(count, flag)])
        )
    return np.vstack(parts)


def score_rgb(score: float) -> tuple[float, float, float]:
    """Red (0) -> yellow (0.5) -> green (1); grey when unknown."""
    if not np.isfinite(score):
        return 0.5, 0.5, 0.5
    score = float(np.clip(score, 0.0, 1.0))
    return min(1.0, 2.0 * (1.0 - score)), min(1.0, 2.0 * score), 0.0
