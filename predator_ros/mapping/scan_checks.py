"""Checks of a scan before odometry: what a LiDAR cannot have measured is refused with a reason, and a
cloud too big to process in time is thinned, so no single input can stall the scan path.

Odometry (KISS-ICP) cost grows with the points and degenerates on clouds without structure, so:
  - non-finite points and points beyond `max_range` (e.g. 1e38 coordinates) are dropped;
  - fewer than `min_points` left, or all within a box of `min_extent` (e.g. one point repeated), and the
    scan is refused ("too_few_points", "degenerate_extent");
  - more than `max_points` and it is thinned evenly (every k-th point) to at most that many.
"""

from __future__ import annotations

import numpy as np

from predator_ros.mapping.config import ScanConfig


def checked_points(points: np.ndarray, config: ScanConfig) -> tuple[np.ndarray, str]:
    """(the usable points, "") or (the rest, why the scan is refused); `points` is (N, 3 + k) float, x, y, z
    first: the other columns (e.g. point times) follow their points."""
    with np.errstate(over="ignore", invalid="ignore"):  # inf for absurd coordinates, NaN for non-finite ones
        squared = np.einsum("ij,ij->i", points[:, :3], points[:, :3])
    points = points[squared <= config.max_range**2]
    if len(points) == 0:
        return points, "empty_scan"
    if len(points) < config.min_points:
        return points, "too_few_points"
    if np.ptp(points[:, :3], axis=0).max() < config.min_extent:
        return points, "degenerate_extent"
    step = -(-len(points) // config.max_points)  # ceil: at most max_points remain
    return (points[::step] if step > 1 else points), ""
