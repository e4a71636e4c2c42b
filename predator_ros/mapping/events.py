"""What the pipeline reports: per scan (keyframes, candidates, drops) and per verified loop.

A LoopEvent carries everything the predator_ros_interfaces/LoopClosure message needs, plus the
raw verifier result (per-point overlap scores for the overlap cloud) and both keyframes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from predator_ros.mapping.acceptance import LoopDecision
from predator_ros.mapping.candidates import Candidate
from predator_ros.mapping.keyframes import Eviction, Keyframe


class VerificationResult(Protocol):
    """What a verifier returns; predator_ros.registration.RegistrationResult has these fields."""

    T_target_source: np.ndarray
    source_overlap: Any  # per-point scores (N,), a scalar mean, or None when not predicted
    target_overlap: Any
    num_inliers: int
    inlier_ratio: float
    fitness: float
    rmse: float
    timings: dict


def loop_covariance(rmse: float, num_inliers: int, points_source: np.ndarray | None, voxel_size: float) -> np.ndarray:
    """6x6 covariance over (x, y, z, rot_x, rot_y, rot_z), as geometry_msgs/PoseWithCovariance orders it.

    A first-order estimate for a transform fitted to n inlier correspondences with residual RMSE r:
    each translation axis is a mean of n residuals, sigma_t = r / sqrt(n); a rotation moves points
    at distance d from the centre by d * angle, so sigma_r = sigma_t / d with d the RMS radius of
    the source cloud. r is floored at the voxel quantisation noise (voxel / sqrt(12)) because a
    near-zero RMSE on voxelised clouds is luck, not precision. It is optimistic (residuals are
    correlated) and meant for relative weighting, not as a calibrated uncertainty.
    """
    sigma_t = max(float(rmse) if np.isfinite(rmse) else np.inf, voxel_size / np.sqrt(12.0)) / np.sqrt(
        max(int(num_inliers), 1)
    )
    radius = 1.0
    if points_source is not None and len(points_source):
        centred = points_source - points_source.mean(axis=0)
        radius = max(float(np.sqrt((centred**2).sum(axis=1).mean())), 1.0)
    return np.diag(np.r_[np.full(3, sigma_t**2), np.full(3, (sigma_t / radius) ** 2)])


def edge_score(source_overlap: float, target_overlap: float, fitness: float) -> float:
    """Score (colour) of a loop edge: mean predicted overlap, or fitness where none is predicted."""
    overlaps = [value for value in (source_overlap, target_overlap) if np.isfinite(value)]
    return float(np.mean(overlaps)) if overlaps else float(fitness)


@dataclass
class LoopEvent:
    source_id: int
    target_id: int
    source_stamp: float
    target_stamp: float
    T_target_source: np.ndarray
    covariance: np.ndarray = field(repr=False)  # 6x6, see loop_covariance
    source_overlap: float  # mean predicted overlap, nan when not predicted
    target_overlap: float
    num_inliers: int
    inlier_ratio: float
    fitness: float
    rmse: float
    accepted: bool
    reason: str  # always set ("accepted: ..." or "rejected: ..."); the message wants "" when accepted
    external: bool = False  # requested through the service rather than found by the search
    signals: dict = field(default_factory=dict, repr=False)
    timings: dict = field(default_factory=dict, repr=False)  # the verifier's, per stage (s)
    failed: tuple[str, ...] = ()  # names of the failed checks when rejected
    hypothesis: str = ""  # the accepted (or reported) hypothesis: prior_free or from_prior
    revoked: bool = False  # accepted at first, rejected by a later pose-graph optimisation
    graph_optimized: bool = False  # the pose graph was re-optimised after this loop
    T_map_odom: np.ndarray = field(default_factory=lambda: np.eye(4), repr=False)  # correction after this loop
    result: Any = field(default=None, repr=False)  # the verifier's own result (per-point scores etc.)
    source: Keyframe | None = field(default=None, repr=False)
    target: Keyframe | None = field(default=None, repr=False)

    @property
    def edge_score(self) -> float:
        return edge_score(self.source_overlap, self.target_overlap, self.fitness)

    def reject_by_pose_graph(self, revoked: bool) -> None:
        """The pose graph found this loop inconsistent with odometry and the other loops."""
        self.accepted, self.revoked, self.failed = False, revoked, ("pose_graph",)
        when = "a later optimisation" if revoked else "the pose graph"
        self.reason = f"rejected: {when} found it inconsistent with odometry and the other loops (GNC outlier)"


def loop_event(
    candidate: Candidate,
    source: Keyframe,
    target: Keyframe,
    verification,
    decision: LoopDecision,
    voxel_size: float,
    T_map_odom: np.ndarray,
) -> LoopEvent:
    """The event of one verified pair; `verification` (the verifier's output) is None when it failed."""
    s, result = decision.signals, decision.result
    T = np.full((4, 4), np.nan) if result is None else np.asarray(result.T_target_source, dtype=float)
    covariance = loop_covariance(s.get("rmse", np.nan), s.get("num_inliers", 0), source.points, voxel_size)
    return LoopEvent(
        source.id,
        target.id,
        source.stamp,
        target.stamp,
        T,
        covariance,
        s.get("source_overlap", np.nan),
        s.get("target_overlap", np.nan),
        s.get("num_inliers", 0),
        s.get("inlier_ratio", np.nan),
        s.get("fitness", np.nan),
        s.get("rmse", np.nan),
        decision.accepted,
        decision.reason,
        candidate.external,
        s,
        dict(getattr(verification, "timings", None) or {}),
        failed=decision.failed,
        hypothesis=decision.hypothesis,
        T_map_odom=T_map_odom,
        result=result,
        source=source,
        target=target,
    )


@dataclass
class ScanEvents:
    """What one call of process_scan or add_odometry did (it may release several held scans)."""

    scans_processed: int = 0
    keyframes: list[Keyframe] = field(default_factory=list)
    candidates: list[Candidate] = field(default_factory=list)  # enqueued for verification
    suppressed: int = 0  # keyframes whose search was skipped after a recent loop
    dropped: list[tuple[float, str]] = field(default_factory=list)  # (scan stamp, reason)
    queue_dropped: list[Candidate] = field(default_factory=list)  # lost to the queue's drop policy
    evictions: list[Eviction] = field(default_factory=list)
    # (the last stamp before, the first of the new timeline, the new session) when the stamps moved for good
    timeline_restart: tuple[float, float, int] | None = None
    # (the scan's stamp, why, the session it starts) where the odometry lost its track (OdometryWatch)
    odometry_breaks: list[tuple[float, str, int]] = field(default_factory=list)


@dataclass
class PairOutcome:
    """Answer to an explicit pair request (the register_keyframes service)."""

    success: bool
    message: str
    event: LoopEvent | None = None
    revoked: list[LoopEvent] = field(default_factory=list)  # earlier loops the pose graph rejected after it
