"""Robust pose from putative correspondences: Open3D RANSAC, then a least-squares refit."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from predator_ros.geometry.transforms import transform_points
from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.preprocess import as_open3d

_registration = o3d.pipelines.registration


def _inliers(T: np.ndarray, source: np.ndarray, target: np.ndarray, distance: float) -> np.ndarray:
    return np.linalg.norm(transform_points(T, source) - target, axis=1) < distance


def estimate(source_points: np.ndarray, target_points: np.ndarray, correspondences: np.ndarray,
             config: RegistrationConfig) -> tuple[np.ndarray, np.ndarray]:
    """(T_target_source, inlier mask over correspondences) from (K, 2) index pairs.

    Open3D scores the final hypothesis against nearest neighbours of the whole clouds, not the
    correspondences, and does not refit it; so we hand it only the corresponded points, count the
    inliers ourselves and refit on them (Kabsch), keeping the refit if it loses no inlier.
    Fewer than ransac_n correspondences give the identity with no inliers.
    """
    if len(correspondences) < config.ransac_n:
        return np.eye(4), np.zeros(len(correspondences), dtype=bool)
    source = source_points[correspondences[:, 0]]
    target = target_points[correspondences[:, 1]]
    pairs = np.repeat(np.arange(len(correspondences))[:, None], 2, axis=1)
    checkers = [_registration.CorrespondenceCheckerBasedOnDistance(config.ransac_distance)]
    if config.edge_length_check > 0:
        checkers.insert(0, _registration.CorrespondenceCheckerBasedOnEdgeLength(config.edge_length_check))
    if config.seed is not None:
        o3d.utility.random.seed(config.seed)
    # Open3D >= 0.12: the second criterion is a confidence, not a validation budget.
    criteria = _registration.RANSACConvergenceCriteria(config.ransac_max_iterations, config.ransac_confidence)
    source_cloud, target_cloud = as_open3d(source), as_open3d(target)
    ransac = _registration.registration_ransac_based_on_correspondence(
        source_cloud, target_cloud, o3d.utility.Vector2iVector(pairs), config.ransac_distance,
        _registration.TransformationEstimationPointToPoint(False), config.ransac_n, checkers, criteria)
    T = np.array(ransac.transformation)
    inliers = _inliers(T, source, target, config.ransac_distance)
    if inliers.sum() >= config.ransac_n:
        T_refit = _registration.TransformationEstimationPointToPoint(False).compute_transformation(
            source_cloud, target_cloud, o3d.utility.Vector2iVector(pairs[inliers]))
        refit_inliers = _inliers(T_refit, source, target, config.ransac_distance)
        if refit_inliers.sum() >= inliers.sum():
            T, inliers = np.array(T_refit), refit_inliers
    return T, inliers
