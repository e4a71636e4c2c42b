"""Odometry for each scan: given with it, matched from an odometry stream by stamp, or estimated
with KISS-ICP (OdometrySource picks per odometry.source).

Matching interpolates between the two odometry poses around the scan stamp (slerp on rotation,
linear on translation) and never extrapolates. A scan newer than the newest odometry waits, up to
`hold_time`, for odometry to catch up; time here is the newest stamp seen on either stream, so a
replay behaves the same at any speed. Every scan that cannot be matched is dropped with a counted
reason, never silently.

OdometryWatch says when KISS-ICP lost its track (a gap in the scans it registered, or a step no vehicle
makes); the pipeline then starts it afresh (`restart_at`).

A restarted robot's odometry starts in a frame of its own. ContinuedOdometry carries it into a loaded
map's odometry frame from one relocalized scan (relocalization.py), so new keyframes continue the saved
trajectory and graph.
"""

from __future__ import annotations

import bisect
from collections import Counter, deque
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.geometry.transforms import (
    from_xyz_rpy,
    interpolate_transform,
    invert,
    rotation_angle_deg,
    scale_motion,
    transform_points,
)
from predator_ros.mapping.config import OdometryConfig


class MatchedScan(NamedTuple):
    stamp: float
    payload: Any  # whatever the caller queued with the scan, e.g. its points
    T_odom_base: np.ndarray


class Released(NamedTuple):
    matched: list[MatchedScan]  # in stamp order
    dropped: list[tuple[float, str]]  # (scan stamp, reason)


class OdometryBuffer:
    def __init__(self, config: OdometryConfig):
        self.config = config
        self._stamps: list[float] = []
        self._poses: list[np.ndarray] = []
        self._pending: list[tuple[float, Any]] = []  # scans waiting for odometry, by stamp
        self._now = -np.inf
        self.dropped: Counter[str] = Counter()

    @property
    def pending(self) -> int:
        return len(self._pending)

    def add_odometry(self, stamp: float, T_odom_base: np.ndarray) -> Released:
        """Record an odometry pose (any order); release the scans it lets us match."""
        index = bisect.bisect_left(self._stamps, stamp)
        if index < len(self._stamps) and self._stamps[index] == stamp:
            self._poses[index] = np.asarray(T_odom_base, dtype=float)
        else:
            self._stamps.insert(index, float(stamp))
            self._poses.insert(index, np.asarray(T_odom_base, dtype=float))
        self._forget_before(self._stamps[-1] - self.config.history)
        return self._release(stamp)

    def add_scan(self, stamp: float, payload: Any) -> Released:
        """Queue a scan; release it (and earlier ones) once matched, or drop those that cannot be."""
        bisect.insort(self._pending, (float(stamp), payload), key=lambda item: item[0])
        return self._release(stamp)

    def match(self, stamp: float) -> tuple[np.ndarray | None, str]:
        """(T_odom_base, "") when the stamp is covered; (None, "wait") or (None, drop reason) otherwise."""
        if not self._stamps or stamp > self._stamps[-1]:
            return None, "wait"
        if stamp < self._stamps[0]:
            return None, "before_odometry_history"
        index = bisect.bisect_left(self._stamps, stamp)
        if self._stamps[index] == stamp:
            return self._poses[index].copy(), ""
        t_a, t_b = self._stamps[index - 1], self._stamps[index]
        if t_b - t_a > self.config.max_stamp_gap:
            return None, "odometry_gap"
        return interpolate_transform(self._poses[index - 1], self._poses[index], (stamp - t_a) / (t_b - t_a)), ""

    def _release(self, stamp: float) -> Released:
        self._now = max(self._now, stamp)
        matched, dropped, waiting = [], [], []
        for scan_stamp, payload in self._pending:
            T, status = self.match(scan_stamp)
            if T is not None:
                matched.append(MatchedScan(scan_stamp, payload, T))
            elif status == "wait" and self._now - scan_stamp <= self.config.hold_time:
                waiting.append((scan_stamp, payload))
            else:
                dropped.append((scan_stamp, "no_odometry" if status == "wait" else status))
        self._pending = waiting
        self.dropped.update(reason for _, reason in dropped)
        return Released(matched, dropped)

    def _forget_before(self, stamp: float) -> None:
        index = bisect.bisect_left(self._stamps, stamp)
        if index > 0:
            del self._stamps[:index], self._poses[:index]


class KissIcpOdometry:
    """LiDAR odometry from the kiss-icp library, for bags without an odometry topic.

    Deskewing is off: it needs per-point times, and on scans taken at one instant (as simulated
    ones are) it adds drift: 0.03 % -> 3.0 % over a 31 m curved drive of 40 constructed scans with
    azimuth-derived times (others saw 0.15 % -> 6.6 % on simulated sequences). The odometry frame
    is the pose of the first scan; T_odom_base is the pose of the scan's own frame.

    KISS-ICP predicts each scan with a constant-velocity model, and its ICP only converges from a
    guess a few degrees and metres off. Sparse bags (every 3rd scan: 3 m apart) break both: the first
    step starts from zero motion, and a street corner turns 60-90 degrees between two scans while
    the model predicts none; one such miss leaves a heading error that grows into hundreds of metres.
    So the initial threshold covers a 3 m step, and when the predicted pose fits the previous scan
    badly, turned guesses are tried and the best-fitting one is handed to KISS-ICP as its prediction.

    The prediction is KISS-ICP's last motion scaled to the time since the last scan it registered (its own model
    assumes one scan period): a scan after a gap (clouds shed by a node that fell behind, a dropped message) is
    predicted where the vehicle has got to by then, not one step on.
    """

    INITIAL_THRESHOLD = 6.0  # m; kiss-icp's 2.0 does not reach a 3 m first step (stuck at ~0.3 m)
    TURN_GUESSES_DEG = tuple(sign * yaw for yaw in range(15, 91, 15) for sign in (-1.0, 1.0))
    MIN_INLIER_FRACTION = 0.5  # of the scan's points near the previous scan, for the predicted pose
    # A cloud that fits nowhere (e.g. random points: KISS-ICP's 500 iterations never converge on one, at up
    # to 0.1 s each) is refused before it enters KISS-ICP's local map, where it would slow down and mislead
    # every later scan. Guesses are ranked with few iterations on at most FIT_POINTS points, so such a cloud
    # costs a bounded few seconds. A scene that changed for good is taken after MAX_REFUSED refusals, unless
    # it has more registration points than a scan has (then it is garbage).
    MIN_FIT = 0.2  # the best guess must bring this share of the scan near the previous scan
    FIT_ITERATIONS = 10  # ICP iterations to rank a guess (real scans converge in a few)
    FIT_POINTS = 20_000  # registration points that rank a guess, at most (real 16-64 beam scans: ~2-5k)
    MAX_REFUSED = 3  # consecutive refused scans, after which the next is registered anyway

    def __init__(self, config: OdometryConfig):
        self.config = config
        self.turn_recoveries = 0  # scans whose prediction was replaced by a turned guess
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next scan is the first, at the identity (an odometry break, pipeline.py)."""
        config = self.config
        try:
            from kiss_icp.config import KISSConfig
            from kiss_icp.kiss_icp import KissICP
            from kiss_icp.registration import get_registration
        except ImportError as error:
            raise ImportError(
                "odometry.source 'kiss_icp' needs the kiss-icp library: pip install 'kiss-icp>=1.3'"
            ) from error
        kiss_config = KISSConfig()
        kiss_config.data.deskew = False
        kiss_config.data.max_range = config.kiss_icp_max_range
        kiss_config.data.min_range = config.kiss_icp_min_range
        kiss_config.mapping.voxel_size = config.kiss_icp_voxel_size
        kiss_config.mapping.max_points_per_voxel = config.kiss_icp_max_points_per_voxel
        kiss_config.adaptive_threshold.initial_threshold = self.INITIAL_THRESHOLD
        self._kiss = KissICP(kiss_config)
        kiss_config.registration.max_num_iterations = self.FIT_ITERATIONS
        self._ranking = get_registration(kiss_config)
        self._no_times = np.zeros(0)
        self._previous: tuple[cKDTree, np.ndarray] | None = None  # previous scan's points and its pose
        self._previous_stamp = 0.0
        self._delta_s = 0.0  # the time KISS-ICP's last_delta took
        self._refused = 0  # consecutive scans refused for fitting nowhere

    @property
    def last_pose(self) -> np.ndarray | None:
        """T_odom_base of the last scan registered, None before the first."""
        return None if self._previous is None else self._previous[1].copy()

    def register(self, points: np.ndarray, stamp: float) -> np.ndarray | None:
        """Register the next scan (N, 3), taken at `stamp` (s, after the last one), and return its T_odom_base;
        None when it fits the previous scan nowhere (refused: KISS-ICP's state is unchanged)."""
        points = np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float64)
        kiss = self._kiss
        # Preprocessed and voxelised once, for the guess, the fit and the registration (deskewing is off, so the
        # preprocessing does not depend on the motion guess).
        source, frame_downsample = kiss.voxelize(kiss.preprocessor.preprocess(points, self._no_times, kiss.last_delta))
        if self._previous is not None:
            elapsed = stamp - self._previous_stamp
            predicted = scale_motion(kiss.last_delta, elapsed / self._delta_s) if self._delta_s > 0 else kiss.last_delta
            delta, fit = self._best_delta(source, predicted)
            if fit < self.MIN_FIT and (self._refused < self.MAX_REFUSED or len(source) > self.FIT_POINTS):
                self._refused += 1
                return None
            kiss.last_delta = delta
            self._delta_s = elapsed
        self._refused = 0
        self._register_voxelised(source, frame_downsample)
        self._previous = (cKDTree(frame_downsample), kiss.last_pose.copy())
        self._previous_stamp = stamp
        return kiss.last_pose.copy()

    def _register_voxelised(self, source: np.ndarray, frame_downsample: np.ndarray) -> None:
        """KISS-ICP's register_frame, from the scan's voxelised points: the library's step preprocesses and voxelises
        the scan again (about 2 % of the odometry's time on 120 k-point scans)."""
        kiss = self._kiss
        sigma = kiss.adaptive_threshold.get_threshold()
        T_guess = kiss.last_pose @ kiss.last_delta
        T_odom_scan = kiss.registration.align_points_to_map(source, kiss.local_map, T_guess, 3 * sigma, sigma)
        kiss.adaptive_threshold.update_model_deviation(invert(T_guess) @ T_odom_scan)
        kiss.local_map.update(frame_downsample, T_odom_scan)
        kiss.last_delta = invert(kiss.last_pose) @ T_odom_scan
        kiss.last_pose = T_odom_scan

    def _best_delta(self, source: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, float]:
        """The motion guess for this scan (its registration points `source`) and how well it fits the previous
        scan: the prediction, or a turned one when that fits badly and the turned one fits better."""
        kiss = self._kiss
        source = source[:: -(-len(source) // self.FIT_POINTS) or 1]  # evenly thinned to at most FIT_POINTS
        sigma = kiss.adaptive_threshold.get_threshold()
        tree, T_odom_previous = self._previous

        def near_previous(T_odom_scan: np.ndarray) -> float:
            distances, _ = tree.query(
                transform_points(invert(T_odom_previous) @ T_odom_scan, source),
                distance_upper_bound=kiss.config.mapping.voxel_size,
            )
            return float(np.mean(np.isfinite(distances)))

        def fit(delta: np.ndarray) -> float:
            return near_previous(
                self._ranking.align_points_to_map(source, kiss.local_map, kiss.last_pose @ delta, 3 * sigma, sigma)
            )

        # Most predictions land on the previous scan as they are: no ranking ICP then (a third of the scan's cost).
        best_fit = near_previous(kiss.last_pose @ predicted)
        if best_fit >= self.MIN_INLIER_FRACTION:
            return predicted, best_fit
        best_fit = fit(predicted)
        if best_fit >= self.MIN_INLIER_FRACTION:
            return predicted, best_fit
        best = predicted
        for yaw in self.TURN_GUESSES_DEG:
            delta = predicted @ from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, np.radians(yaw))
            delta_fit = fit(delta)
            if delta_fit > best_fit:
                best, best_fit = delta, delta_fit
        self.turn_recoveries += best is not predicted
        return best, best_fit


class KissIcpProcess:
    """KissIcpOdometry in a child process, with the same register(). Each of KISS-ICP's C++ calls holds
    Python's global lock for 40-110 ms on a 64-beam scan, which would stall every other thread of the
    process (service answers, the verifier) that long; across a pipe, the scan thread waits without it."""

    STOP_TIMEOUT_S = 1.0  # then a registration in progress is killed

    def __init__(self, config: OdometryConfig):
        import multiprocessing

        context = multiprocessing.get_context("spawn")  # no fork of a process with middleware threads
        self._pipe, child = context.Pipe()
        self._process = context.Process(target=_serve_kiss_icp, args=(config, child), name="kiss-icp", daemon=True)
        self._process.start()
        child.close()
        self.turn_recoveries = 0

    def register(self, points: np.ndarray, stamp: float) -> np.ndarray | None:
        return self._call((np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float64), stamp))

    def reset(self) -> None:
        self._call(None)

    def _call(self, scan: tuple[np.ndarray, float] | None) -> np.ndarray | None:
        """The child's answer to `scan`, (points, stamp) (None: reset)."""
        self._pipe.send(scan)
        outcome, self.turn_recoveries = self._pipe.recv()
        if isinstance(outcome, Exception):
            raise outcome
        return outcome

    def close(self) -> None:
        self._pipe.close()  # the child sees the end of its input and exits
        self._process.join(self.STOP_TIMEOUT_S)
        if self._process.is_alive():
            self._process.kill()


def _serve_kiss_icp(config: OdometryConfig, pipe) -> None:
    """The child of KissIcpProcess: register what comes down the pipe until it closes."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it closes the pipe
    odometry = KissIcpOdometry(config)
    while True:
        try:
            scan = pipe.recv()
        except (EOFError, OSError):
            return
        try:
            outcome = odometry.reset() if scan is None else odometry.register(*scan)
        except Exception as error:  # noqa: BLE001 - handed to the parent, which counts the scan as failed
            outcome = error
        pipe.send((outcome, odometry.turn_recoveries))


class OdometrySource:
    """Resolves scans to posed scans: a pose given with the scan wins, else KISS-ICP (odometry.source
    'kiss_icp') or the stamped stream fed through `odometry()` ('topic'). Scans must come in stamp order
    (KISS-ICP and the keyframes are sequential): one at or before the newest so far is dropped as
    'stamp_not_increasing'. Not thread-safe: one caller."""

    def __init__(self, config: OdometryConfig):
        self.buffer = OdometryBuffer(config)
        kiss_icp = KissIcpProcess if config.kiss_icp_process else KissIcpOdometry
        self.kiss_icp = kiss_icp(config) if config.source == "kiss_icp" else None
        self.newest_scan = -np.inf

    def scan(self, stamp: float, points: np.ndarray, T_odom_base: np.ndarray | None = None) -> Released:
        if not stamp > self.newest_scan:
            return Released([], [(stamp, "stamp_not_increasing")])
        self.newest_scan = stamp
        if T_odom_base is None and self.kiss_icp is not None:
            T_odom_base = self.kiss_icp.register(points, stamp)
            if T_odom_base is None:
                return Released([], [(stamp, "odometry_no_fit")])
        if T_odom_base is not None:
            return Released([MatchedScan(stamp, points, np.asarray(T_odom_base, dtype=float))], [])
        return self.buffer.add_scan(stamp, points)

    def odometry(self, stamp: float, T_odom_base: np.ndarray) -> Released:
        return self.buffer.add_odometry(stamp, T_odom_base)

    def restart_at(self, stamp: float, points: np.ndarray) -> Released:
        """KISS-ICP starts afresh from the last scan it was given (its track broke there): that scan is the first of
        its new odometry frame, at the identity."""
        self.kiss_icp.reset()
        return Released([MatchedScan(stamp, points, self.kiss_icp.register(points, stamp))], [])

    def forget_odometry(self) -> Released:
        """The odometry stream moved to another timeline: its history goes, and the scans held for it are
        dropped ('odometry_timeline_restart')."""
        held, self.buffer = self.buffer._pending, OdometryBuffer(self.buffer.config)
        return Released([], [(stamp, "odometry_timeline_restart") for stamp, _ in held])

    def close(self) -> None:
        """Stop KISS-ICP's child process, if it has one."""
        if isinstance(self.kiss_icp, KissIcpProcess):
            self.kiss_icp.close()


class ContinuedOdometry:
    """A new session's odometry (an OdometrySource), carried into the loaded map's odometry frame.

    The scan at `stamp` lies at `T_saved_odom_base` in the saved odometry frame (the relocalization, through
    the loaded map -> odom correction); once odometry gives that scan its pose, every pose is carried by the
    same offset T_saved_odom_odom. Scans matched before it are dropped ('before_relocalization'); when the
    relocalized scan itself was dropped (no odometry for it), `lost` is set and later ones are dropped too,
    so the caller can relocalize again.
    """

    def __init__(self, source: OdometrySource, stamp: float, T_saved_odom_base: np.ndarray):
        self.source, self.stamp, self.T_saved_odom_base = source, stamp, np.asarray(T_saved_odom_base, dtype=float)
        self.T_saved_odom_odom: np.ndarray | None = None  # fixed by the relocalized scan
        self.lost = False

    def scan(self, stamp: float, points: np.ndarray, T_odom_base: np.ndarray | None = None) -> Released:
        return self._carried(self.source.scan(stamp, points, T_odom_base))

    def odometry(self, stamp: float, T_odom_base: np.ndarray) -> Released:
        return self._carried(self.source.odometry(stamp, T_odom_base))

    def forget_odometry(self) -> Released:
        return self.source.forget_odometry()

    def restart_at(self, stamp: float, points: np.ndarray) -> Released:
        return self._carried(self.source.restart_at(stamp, points))

    def close(self) -> None:
        self.source.close()

    @property
    def newest_scan(self) -> float:
        return self.source.newest_scan

    def _carried(self, released: Released) -> Released:
        matched, dropped = [], list(released.dropped)
        self.lost |= any(stamp == self.stamp for stamp, _ in released.dropped) and self.T_saved_odom_odom is None
        for scan in released.matched:
            if self.T_saved_odom_odom is None and scan.stamp == self.stamp:
                self.T_saved_odom_odom = self.T_saved_odom_base @ invert(scan.T_odom_base)
            if self.T_saved_odom_odom is None:
                self.lost |= scan.stamp > self.stamp
                dropped.append((scan.stamp, "before_relocalization"))
            else:
                matched.append(scan._replace(T_odom_base=self.T_saved_odom_odom @ scan.T_odom_base))
        return Released(matched, dropped)


class OdometryWatch:
    """Says when KISS-ICP lost its track, from the scans it registered, in order: a gap of more than
    `break_gap_periods` typical periods (clouds shed or lost before it, or refused by it: its constant-velocity
    prediction then misses by several steps), or a step faster than `break_max_speed` or turning faster than
    `break_max_turn_rate_deg` (a registration that converged somewhere wrong)."""

    WINDOW = 50  # recent periods the typical one is taken from
    MIN_PERIODS = 5  # periods seen before gaps are judged
    # The typical period is a low percentile of the recent ones: gaps only lengthen periods, so with many clouds
    # shed the median would take a gap for the period (it takes most of the window in gaps to move this one).
    PERIOD_PERCENTILE = 25

    def __init__(self, config: OdometryConfig):
        self.config = config
        self._periods: deque[float] = deque(maxlen=self.WINDOW)
        self._previous: tuple[float, np.ndarray] | None = None  # the last registered scan's stamp and pose

    def check(self, stamp: float, T_odom_base: np.ndarray) -> tuple[str, np.ndarray]:
        """("", T_odom_base) when the scan continues the track; else (why it broke, the best guess of its pose):
        'scan_gap' (the pose as registered), 'implausible_speed' or 'implausible_turn' (the previous pose: no step
        is likelier than that one)."""
        previous, self._previous = self._previous, (stamp, T_odom_base)
        if previous is None:
            return "", T_odom_base
        c, period = self.config, stamp - previous[0]
        enough = len(self._periods) >= self.MIN_PERIODS
        typical = np.percentile(self._periods, self.PERIOD_PERCENTILE) if enough else np.inf
        self._periods.append(period)  # gaps too: a sensor slower for good is no break after a while
        if period > c.break_gap_periods * typical:
            return "scan_gap", T_odom_base
        step = invert(previous[1]) @ T_odom_base
        if np.linalg.norm(step[:3, 3]) > c.break_max_speed * period:
            return "implausible_speed", previous[1]
        if rotation_angle_deg(step[:3, :3]) > c.break_max_turn_rate_deg * period:
            return "implausible_turn", previous[1]
        return "", T_odom_base

    def restart(self, stamp: float, T_odom_base: np.ndarray) -> None:
        """The track goes on from this scan, at this pose (the first of a new odometry segment)."""
        self._previous = (stamp, T_odom_base)

    def forget(self) -> None:
        """The next scan's pose is in another frame (odometry carried): it is not compared with the last one."""
        self._previous = None
