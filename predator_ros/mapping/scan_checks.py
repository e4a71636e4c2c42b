"""Checks of a scan before odometry: what a LiDAR cannot have measured is refused with a reason, and a
cloud too big to process in time is thinned, so no single input can stall the scan path.

Odometry (KISS-ICP) cost grows with the points and degenerates on clouds without structure, so:
  - non-finite points and points beyond `max_range` (e.g. 1e38 coordinates) are dropped;
  - fewer than `min_points` left, or all within a box of `min_extent` (e.g. one point repeated), and the
    scan is refused ("too_few_points", "degenerate_extent");
  - more than `max_points` and it is thinned evenly (every k-th point) to at most that many.

Stamps (StampTimeline): KISS-ICP and the keyframes are sequential, so a scan must come after the last one. A
wild stamp (a driver glitch, a corrupt header) must not become "the last one", or every later scan would be
refused: a stamp more than `max_stamp_jump` ahead is refused too, and when refused stamps keep agreeing among
themselves (`timeline_restart` in a row) the stream really moved to another timeline, which is then taken.
"""

from __future__ import annotations

import numpy as np

from predator_ros.mapping.config import ScanConfig

RESTART = "restart"  # StampTimeline.check: taken, on a new timeline


def checked_points(points: np.ndarray, config: ScanConfig) -> tuple[np.ndarray, str]:
    """(the usable points, "") or (the rest, why the scan is refused); `points` is (N, 3 + k) float, x, y, z
    first: the other columns (e.g. point times) follow their points."""
    with np.errstate(over="ignore", invalid="ignore"):  # inf for absurd coordinates, NaN for non-finite ones
        squared = np.einsum("ij,ij->i", points[:, :3], points[:, :3])
    kept = squared <= config.max_range**2
    if not kept.all():  # the usual scan keeps all: no copy
        points = points[kept]
    if len(points) == 0:
        return points, "empty_scan"
    if len(points) < config.min_points:
        return points, "too_few_points"
    xyz = np.ascontiguousarray(points[:, :3].T)  # reductions along rows of 3 columns are ~10x slower
    if (xyz.max(axis=1) - xyz.min(axis=1)).max() < config.min_extent:
        return points, "degenerate_extent"
    step = -(-len(points) // config.max_points)  # ceil: at most max_points remain
    return (points[::step] if step > 1 else points), ""


class StampTimeline:
    """Which stamps continue a stream: a stamp must be after the newest one taken (or, with `reorder`, less than
    that before it), by at most `config.max_stamp_jump`. Refused stamps that agree among themselves (each after
    the previous refused one, by at most the jump), `config.timeline_restart` in a row, are a new timeline: the
    last of them is taken (RESTART)."""

    def __init__(self, config: ScanConfig, reorder: float = 0.0):
        self.config, self.reorder = config, reorder
        self.newest: float | None = None  # the newest stamp taken
        self._refused: list[float] = []  # the refused stamps in a row that agree so far

    def check(self, stamp: float) -> str:
        """ "" (taken), RESTART (taken, on a new timeline), or why the stamp is refused."""
        jump = self.config.max_stamp_jump
        if self.newest is None or -self.reorder < stamp - self.newest <= jump:
            self.newest, self._refused = stamp if self.newest is None else max(stamp, self.newest), []
            return ""
        if self._refused and not 0.0 < stamp - self._refused[-1] <= jump:
            self._refused = []
        self._refused.append(stamp)
        if len(self._refused) >= self.config.timeline_restart:
            self.newest, self._refused = stamp, []
            return RESTART
        return "stamp_jump" if stamp > self.newest else "stamp_not_increasing"
