"""Trajectories: ground truth looked up by stamp, absolute trajectory error, simulated odometry drift.

ATE follows the usual protocol (Sturm et al., TUM RGB-D benchmark): the estimated positions are
rigidly aligned to the ground truth (rotation and translation, no scale: LiDAR odometry has metric
scale) by least squares (Horn/Umeyama), then the RMSE of the position differences is taken.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from predator_ros.geometry.transforms import interpolate_transform, invert, make_transform


class Trajectory:
    """Stamped poses (e.g. T_world_velodyne of /kitti/ground_truth) with interpolation by stamp."""

    def __init__(self, max_gap: float = 0.5):
        self.max_gap = max_gap
        self._stamps: list[float] = []
        self._poses: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp: float, T: np.ndarray) -> None:
        index = bisect.bisect_left(self._stamps, stamp)
        self._stamps.insert(index, float(stamp))
        self._poses.insert(index, np.asarray(T, dtype=float))

    def at(self, stamp: float) -> np.ndarray | None:
        """The pose at `stamp` (interpolated between neighbours at most max_gap apart), else None."""
        index = bisect.bisect_left(self._stamps, stamp)
        if index < len(self._stamps) and abs(self._stamps[index] - stamp) < 1e-6:
            return self._poses[index]
        if index == 0 or index == len(self._stamps) or self._stamps[index] - self._stamps[index - 1] > self.max_gap:
            return None
        t_a, t_b = self._stamps[index - 1], self._stamps[index]
        return interpolate_transform(self._poses[index - 1], self._poses[index], (stamp - t_a) / (t_b - t_a))

    def poses_at(self, stamps) -> np.ndarray:
        """(N, 4, 4) poses at `stamps`, NaN where the trajectory does not cover a stamp."""
        return np.array([pose if (pose := self.at(s)) is not None else np.full((4, 4), np.nan) for s in stamps])


def align_rigid(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """T (4x4) minimising sum ||T(estimate_i) - reference_i||^2 over (N, 3) positions (Umeyama, no scale)."""
    mean_e, mean_r = estimate.mean(axis=0), reference.mean(axis=0)
    U, _, Vt = np.linalg.svd((reference - mean_r).T @ (estimate - mean_e))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])  # a rotation, never a reflection
    R = U @ D @ Vt
    return make_transform(R, mean_r - R @ mean_e)


def ate_rmse(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Absolute trajectory error (m) of (N, 3) positions after rigid alignment; rows with NaN are skipped."""
    valid = np.isfinite(estimate).all(axis=1) & np.isfinite(reference).all(axis=1)
    if valid.sum() < 3:
        return float("nan")
    estimate, reference = estimate[valid], reference[valid]
    T = align_rigid(estimate, reference)
    aligned = estimate @ T[:3, :3].T + T[:3, 3]
    return float(np.sqrt(np.mean(np.sum((aligned - reference) ** 2, axis=1))))


@dataclass(frozen=True)
class Drift:
    """Systematic odometry error per metre driven: scale error of the translation and heading bias.

    KITTI-style bags carry ground truth but no odometry; replaying them with the ground truth as
    odometry would leave loop closure nothing to correct. This makes a drifting odometry from it,
    deterministically: each step's translation is scaled by (1 + scale) and the heading turned by
    yaw_deg_per_m times the step length. The default, 2 % and 0.02 deg/m, is a mediocre LiDAR
    odometry (good ones drift about 0.5-1 % on KITTI), so loop closure has something to correct.
    """

    scale: float = 0.02
    yaw_deg_per_m: float = 0.02

    @property
    def zero(self) -> bool:
        return self.scale == 0.0 and self.yaw_deg_per_m == 0.0


class DriftingOdometry:
    """Turns a stream of ground-truth poses (in stamp order) into odometry with `drift`; the first pose
    is kept, so odometry and ground truth share their frame at the start."""

    def __init__(self, drift: Drift):
        self.drift = drift
        self._last_truth: np.ndarray | None = None
        self._last_odometry: np.ndarray | None = None

    def step(self, T_world_base: np.ndarray) -> np.ndarray:
        T_world_base = np.asarray(T_world_base, dtype=float)
        if self._last_truth is None:
            self._last_truth, self._last_odometry = T_world_base, T_world_base.copy()
            return T_world_base.copy()
        motion = invert(self._last_truth) @ T_world_base
        length = float(np.linalg.norm(motion[:3, 3]))
        yaw = Rotation.from_euler("z", self.drift.yaw_deg_per_m * length, degrees=True).as_matrix()
        drifted = make_transform(yaw @ motion[:3, :3], (1.0 + self.drift.scale) * motion[:3, 3])
        self._last_truth, self._last_odometry = T_world_base, self._last_odometry @ drifted
        return self._last_odometry.copy()
