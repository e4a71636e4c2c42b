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

RecentMotion: the last scans' poses, whose motion deskews a keyframe's points (geometry/deskew.py).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from predator_ros.geometry.deskew import NO_MOTION_YET, NOT_DESKEWED, deskew_by_last_step
from predator_ros.mapping.config import MappingConfig, ScanConfig
from predator_ros.mapping.stats import MappingStats

RESTART = "restart"  # StampTimeline.check: taken, on a new timeline


def checked_scan(
    stamp: float, points: np.ndarray, point_times: np.ndarray | None, config: ScanConfig
) -> tuple[np.ndarray, str]:
    """(the usable points, "") or (the points, why the scan is refused): the shape, the point times (N,), the
    stamp, then checked_points. With times, the points come back (N, 4): the times follow their points."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        return points, "bad_shape"
    if point_times is not None:
        point_times = np.asarray(point_times, dtype=float).reshape(-1)
        if len(point_times) != len(points):
            return points, "bad_point_times"
        points = np.column_stack([points, point_times])
    if not np.isfinite(stamp):
        return points, "bad_stamp"
    return checked_points(points, config)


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


class RecentMotion:
    def __init__(self):
        self._posed: deque[tuple[float, np.ndarray]] = deque(maxlen=3)  # the last scans' (stamp, T_odom_base)

    def add(self, stamp: float, T_odom_base: np.ndarray) -> None:
        self._posed.append((stamp, T_odom_base))

    def clear(self) -> None:
        self._posed.clear()

    def deskewed(self, points: np.ndarray, config: MappingConfig, stats: MappingStats) -> np.ndarray | None:
        """The scan's points (N, 3), deskewed when they came with times (N, 4), by the motion of the last step
        (constant velocity); as they are without times, and counted as not_deskewed when the times span over
        scan.max_sweep_s or a gap in the scans hides the motion. None (no keyframe from this scan) when it is
        smeared and cannot be deskewed: counted as no_motion_yet for the first two scans, whose motion is not
        known (a smeared first keyframe put loops to it 1-2 m off), as turning when the turn rate changed too
        fast (scan.max_turn_error)."""
        if points.shape[1] == 3:
            return points
        if np.ptp(points[:, 3]) > config.scan.max_sweep_s:
            stats.add("counts", NOT_DESKEWED)
            return points[:, :3]
        if len(self._posed) < 3:
            stats.add("counts", NO_MOTION_YET)
            return None
        with stats.time("deskew"):
            deskewed, outcome = deskew_by_last_step(
                points[:, :3],
                points[:, 3],
                [T_odom_base for _, T_odom_base in self._posed],
                [stamp for stamp, _ in self._posed],
                config.odometry.max_stamp_gap,
                config.scan.max_turn_error,
            )
        stats.add("counts", outcome)
        return deskewed
