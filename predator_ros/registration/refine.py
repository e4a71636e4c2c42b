"""Local refinement (point-to-plane ICP, generalized ICP) and pose scoring, via Open3D."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.preprocess import ensure_normals, search_param

_registration = o3d.pipelines.registration


def refine(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    T_init: np.ndarray,
    method: str,
    config: RegistrationConfig,
) -> np.ndarray:
    """Refined T_target_source starting from T_init; method is a RegistrationConfig.refinement."""
    if method == "none":
        return T_init
    criteria = _registration.ICPConvergenceCriteria(max_iteration=config.refine_max_iterations)
    if method == "point_to_plane":
        ensure_normals(target, config)
        result = _registration.registration_icp(
            source,
            target,
            config.refine_distance,
            T_init,
            _registration.TransformationEstimationPointToPlane(),
            criteria,
        )
    elif method == "gicp":
        # Estimate covariances with our neighbourhood instead of Open3D's fixed 20-NN default.
        for cloud in (source, target):
            if not cloud.has_covariances():
                cloud.estimate_covariances(search_param(config))
        result = _registration.registration_generalized_icp(
            source,
            target,
            config.refine_distance,
            T_init,
            _registration.TransformationEstimationForGeneralizedICP(),
            criteria,
        )
    else:
        raise ValueError(f"unknown refinement {method!r}")
    return np.array(result.transformation)


def evaluate(
    source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, T_target_source: np.ndarray, distance: float
) -> tuple[float, float]:
    """(fitness, rmse): fraction of source points with a target point within `distance`, and
    the RMS distance of those pairs, at exactly the returned pose."""
    result = _registration.evaluate_registration(source, target, distance, T_target_source)
    return float(result.fitness), float(result.inlier_rmse)
