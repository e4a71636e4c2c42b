"""Robust pose from putative correspondences: Open3D RANSAC or ROBIN + GNC, then a least-squares refit.

Both estimators end in the same step: count the correspondences within ransac_distance under the
estimated pose and refit on them (Kabsch), so num_inliers / inlier_ratio mean the same for either.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from predator_ros.geometry.transforms import transform_points
from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.preprocess import as_open3d

_registration = o3d.pipelines.registration
KISS_MATCHER_HINT = "the 'robin_gnc' estimator needs KISS-Matcher: pip install kiss-matcher==1.0.2"


def _inliers(T: np.ndarray, source: np.ndarray, target: np.ndarray, distance: float) -> np.ndarray:
    return np.linalg.norm(transform_points(T, source) - target, axis=1) < distance


def _ransac(source: np.ndarray, target: np.ndarray, config: RegistrationConfig) -> np.ndarray:
    """Open3D RANSAC on corresponded point rows (row i of source matches row i of target)."""
    pairs = np.repeat(np.arange(len(source))[:, None], 2, axis=1)
    checkers = [_registration.CorrespondenceCheckerBasedOnDistance(config.ransac_distance)]
    if config.edge_length_check > 0:
        checkers.insert(0, _registration.CorrespondenceCheckerBasedOnEdgeLength(config.edge_length_check))
    if config.seed is not None:
        o3d.utility.random.seed(config.seed)
    # Open3D >= 0.12: the second criterion is a confidence, not a validation budget.
    criteria = _registration.RANSACConvergenceCriteria(config.ransac_max_iterations, config.ransac_confidence)
    ransac = _registration.registration_ransac_based_on_correspondence(
        as_open3d(source),
        as_open3d(target),
        o3d.utility.Vector2iVector(pairs),
        config.ransac_distance,
        _registration.TransformationEstimationPointToPoint(False),
        config.ransac_n,
        checkers,
        criteria,
    )
    return np.array(ransac.transformation)


def _robin_gnc(source: np.ndarray, target: np.ndarray, config: RegistrationConfig) -> np.ndarray:
    """KISS-Matcher on given correspondences: ROBIN's max clique of pairwise-consistent ones, then a
    GNC-TLS rotation and translation; identity when it finds no valid solution."""
    try:
        import kiss_matcher
    except ImportError as error:
        raise ImportError(KISS_MATCHER_HINT) from error
    # Gains times voxel_size 1 m give the bounds in metres; no clamping, so the configured bound is used.
    bound = config.robin_noise_bound
    matcher = kiss_matcher.KISSMatcher(
        kiss_matcher.KISSMatcherConfig(
            voxel_size=1.0,
            robin_noise_bound_gain=bound,
            solver_noise_bound_gain=bound,
            enable_noise_bound_clamping=False,
        )
    )
    solution = matcher.prune_and_solve(source.astype(np.float32), target.astype(np.float32))
    T = np.eye(4)
    if solution.valid:
        T[:3, :3], T[:3, 3] = solution.rotation, solution.translation
    return T


_ESTIMATORS = {"ransac": _ransac, "robin_gnc": _robin_gnc}


def estimate(
    source_points: np.ndarray, target_points: np.ndarray, correspondences: np.ndarray, config: RegistrationConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(T_target_source, inlier mask over correspondences) from (K, 2) index pairs, by config.estimator.

    Open3D's RANSAC scores the final hypothesis against nearest neighbours of the whole clouds, not
    the correspondences, and does not refit it; so estimators get only the corresponded points, and
    we count the inliers ourselves and refit on them, keeping the refit if it loses no inlier.
    Fewer than ransac_n correspondences give the identity with no inliers.
    """
    if len(correspondences) < config.ransac_n:
        return np.eye(4), np.zeros(len(correspondences), dtype=bool)
    source = source_points[correspondences[:, 0]]
    target = target_points[correspondences[:, 1]]
    T = _ESTIMATORS[config.estimator](source, target, config)
    inliers = _inliers(T, source, target, config.ransac_distance)
    if inliers.sum() >= config.ransac_n:
        pairs = np.repeat(np.flatnonzero(inliers)[:, None], 2, axis=1)
        T_refit = _registration.TransformationEstimationPointToPoint(False).compute_transformation(
            as_open3d(source), as_open3d(target), o3d.utility.Vector2iVector(pairs)
        )
        refit_inliers = _inliers(T_refit, source, target, config.ransac_distance)
        if refit_inliers.sum() >= inliers.sum():
            T, inliers = np.array(T_refit), refit_inliers
    return T, inliers
