"""What every registration method returns: the pose plus the raw evidence behind it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from predator_ros.geometry.transforms import rotation_angle_deg

# Every result carries all stages; a stage a method does not run takes 0 s.
STAGES = ("preprocess", "encode", "match", "sample", "correspond", "ransac", "refine", "total")


def empty_timings() -> dict[str, float]:
    return dict.fromkeys(STAGES, 0.0)


@dataclass
class RegistrationResult:
    """Outcome of registering a source cloud onto a target cloud.

    Success is not judged here (that needs ground truth or a policy); these are the raw outputs.

    T_target_source: (4, 4) float64, maps source points into the target frame.
    source_points, target_points: (N, 3) / (M, 3) voxelised clouds that the indices below refer to.
    source_overlap, target_overlap: (N,) / (M,) predicted overlap probabilities (PREDATOR only,
        None for classical methods); likewise source_matchability, target_matchability.
    correspondences: (K, 2) int64 [source index, target index] pairs fed to RANSAC; (0, 2) for
        the local methods ICP and GICP.
    num_inliers: correspondences within ransac_distance under the robust estimate (config.estimator,
        after its inlier refit, before refinement); the same count for RANSAC and ROBIN + GNC.
    inlier_ratio: num_inliers / K, 0.0 when K = 0.
    fitness: fraction of source points with a target point within the final stage's distance
        (refine_distance after refinement, ransac_distance without) under T_target_source.
    rmse: RMS distance of those inlier pairs, metres.
    timings: seconds per stage: preprocess (validation; voxelisation for classical methods),
        encode (PREDATOR: crop, voxel pyramid and encoder; FPFH: normals and features), match
        (network overlap attention and decoder), sample, correspond (descriptor nearest
        neighbours), ransac (the robust estimator, RANSAC or ROBIN + GNC, incl. the inlier refit),
        refine (incl. its normals or covariances, and the final fitness/rmse), total.
    method: e.g. 'predator/prob_om', 'fpfh_ransac', 'icp', 'gicp'.
    init_T_target_source: the initial guess given by the caller (None if none), kept for consistency checks.
    """

    T_target_source: np.ndarray
    source_points: np.ndarray
    target_points: np.ndarray
    correspondences: np.ndarray
    num_inliers: int
    inlier_ratio: float
    fitness: float
    rmse: float
    method: str
    timings: dict[str, float] = field(default_factory=empty_timings)
    source_overlap: np.ndarray | None = None
    target_overlap: np.ndarray | None = None
    source_matchability: np.ndarray | None = None
    target_matchability: np.ndarray | None = None
    init_T_target_source: np.ndarray | None = None

    @property
    def translation(self) -> np.ndarray:
        return self.T_target_source[:3, 3]

    @property
    def rotation_deg(self) -> float:
        """Angle of the estimated rotation, degrees."""
        return rotation_angle_deg(self.T_target_source[:3, :3])

    def __repr__(self) -> str:
        x, y, z = self.translation
        return (
            f"RegistrationResult({self.method})\n"
            f"  translation    : [{x:.3f}, {y:.3f}, {z:.3f}] m\n"
            f"  rotation angle : {self.rotation_deg:.3f} deg\n"
            f"  inliers        : {self.num_inliers} / {len(self.correspondences)} "
            f"correspondences (ratio {self.inlier_ratio:.3f})\n"
            f"  fitness / rmse : {self.fitness:.3f} / {self.rmse:.4f} m\n"
            f"  points         : {len(self.source_points)} source, {len(self.target_points)} target\n"
            f"  time total     : {self.timings.get('total', 0.0) * 1e3:.1f} ms"
        )
