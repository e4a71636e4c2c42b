"""The steps every method shares after it has correspondences (or an initial guess).

Global methods (PREDATOR, FPFH) call `solve_correspondences`; local methods (ICP, GICP) call
`finish` directly with their initial guess. One code path, so timings and fitness are comparable.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.refine import evaluate, refine
from predator_ros.registration.result import RegistrationResult
from predator_ros.registration.robust import estimate
from predator_ros.registration.timing import timed


def finish(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    T: np.ndarray,
    refinement: str,
    config: RegistrationConfig,
    timings: dict,
    method: str,
    *,
    correspondences: np.ndarray | None = None,
    inliers: np.ndarray | None = None,
    init_T_target_source: np.ndarray | None = None,
    **scores,
) -> RegistrationResult:
    """Refine T with `refinement`, score the final pose and pack the result.

    `scores` are the optional per-point arrays of RegistrationResult (source_overlap, ...).
    """
    correspondences = np.zeros((0, 2), np.int64) if correspondences is None else correspondences
    num_inliers = 0 if inliers is None else int(inliers.sum())
    with timed(timings, "refine"):
        T = refine(source, target, T, refinement, config)
        distance = config.ransac_distance if refinement == "none" else config.refine_distance
        fitness, rmse = evaluate(source, target, T, distance)
    return RegistrationResult(
        T_target_source=T,
        source_points=np.array(source.points),
        target_points=np.array(target.points),
        correspondences=correspondences,
        num_inliers=num_inliers,
        inlier_ratio=num_inliers / len(correspondences) if len(correspondences) else 0.0,
        fitness=fitness,
        rmse=rmse,
        method=method,
        timings=timings,
        init_T_target_source=init_T_target_source,
        **scores,
    )


def solve_correspondences(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    correspondences: np.ndarray,
    config: RegistrationConfig,
    timings: dict,
    method: str,
    init_T_target_source: np.ndarray | None = None,
    **scores,
) -> RegistrationResult:
    """config.estimator (RANSAC or ROBIN + GNC) on (K, 2) [source, target] index pairs, then config.refinement."""
    with timed(timings, "ransac"):
        T, inliers = estimate(np.asarray(source.points), np.asarray(target.points), correspondences, config)
    return finish(
        source,
        target,
        T,
        config.refinement,
        config,
        timings,
        method,
        correspondences=correspondences,
        inliers=inliers,
        init_T_target_source=init_T_target_source,
        **scores,
    )
