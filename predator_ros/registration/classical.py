"""Classical baselines in the PREDATOR API, for an honest comparison.

All share preprocessing (voxel grid, normals), RANSAC, refinement and scoring with PREDATOR
(see pipeline.py), so they differ only in how the pose hypothesis is found.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.matching import match_features
from predator_ros.registration.pipeline import finish, solve_correspondences
from predator_ros.registration.preprocess import as_open3d, ensure_normals, voxelise
from predator_ros.registration.result import RegistrationResult, empty_timings
from predator_ros.registration.timing import timed
from predator_ros.registration.validation import validate_init


def _prepare(source, target, init_T_target_source, config: RegistrationConfig, timings: dict):
    """(init, source cloud, target cloud): the validated guess and both clouds voxelised."""
    init = validate_init(init_T_target_source)
    with timed(timings, "preprocess"):
        clouds = as_open3d(voxelise(source, "source", config)), as_open3d(voxelise(target, "target", config))
    return init, *clouds


class FpfhRansac:
    """FPFH features + mutual nearest-neighbour matching + RANSAC (+ config.refinement).

    Tuning for V = 0.3 m LiDAR voxels (RegistrationConfig defaults), measured on a generated
    HDL-64 drive (seed 7, 'grid' style, ~22k voxels per scan; 11 pairs 5-10 m apart, 7 pairs
    20-30 m apart at 44-61% overlap; RANSAC alone):
      fpfh_radius = 10 V (3.0 m), fpfh_max_nn = 100: inlier ratio 0.06-0.19 on the near pairs
        (5 V: 0.04-0.11), 4/7 far pairs registered (5 V: 3/7); 15 V with 200 neighbours raised
        the inlier ratio a little, registered no more pairs and was 35% slower.
      normal_radius = 2.5 V (0.75 m): 3 V gave slightly lower inlier ratios (at 5 V FPFH).
      Matching uses every voxel point (there is no score to focus sampling), mutual filter on by
        default: it keeps ~11% of the two-way matches at 1.5x their inlier ratio, and registered
        4/4 test pairs vs 3/4 without it.
      RANSAC gets the same threshold, checkers and iteration/confidence budget as PREDATOR;
        10x the iterations registered no additional far pair.
    The robust estimator is config.estimator like PREDATOR's; the default config pins 'ransac'.
    `init_T_target_source` is not used (a global method); it is validated and kept in the result.
    """

    def __init__(self, config: RegistrationConfig | None = None):
        self.config = config if config is not None else RegistrationConfig(mutual=True, estimator="ransac")

    def features(self, cloud: o3d.geometry.PointCloud) -> np.ndarray:
        """(N, 33) FPFH descriptors of a voxelised cloud (normals estimated if missing)."""
        ensure_normals(cloud, self.config)
        search = o3d.geometry.KDTreeSearchParamHybrid(radius=self.config.fpfh_radius, max_nn=self.config.fpfh_max_nn)
        return np.asarray(o3d.pipelines.registration.compute_fpfh_feature(cloud, search).data).T

    def register(self, source, target, init_T_target_source=None) -> RegistrationResult:
        timings = empty_timings()
        with timed(timings, "total"):
            init, source_cloud, target_cloud = _prepare(source, target, init_T_target_source, self.config, timings)
            with timed(timings, "encode"):
                source_features, target_features = self.features(source_cloud), self.features(target_cloud)
            with timed(timings, "correspond"):
                correspondences = match_features(source_features, target_features, self.config.mutual)
            return solve_correspondences(
                source_cloud,
                target_cloud,
                correspondences,
                self.config,
                timings,
                "fpfh_ransac",
                init_T_target_source=init,
            )


class _LocalMethod:
    """Refinement alone from the initial guess (identity when None): fails without a good guess."""

    refinement = ""
    method = ""

    def __init__(self, config: RegistrationConfig | None = None):
        base = config if config is not None else RegistrationConfig()
        self.config = base.replace(refinement=self.refinement)

    def register(self, source, target, init_T_target_source=None) -> RegistrationResult:
        timings = empty_timings()
        with timed(timings, "total"):
            init, source_cloud, target_cloud = _prepare(source, target, init_T_target_source, self.config, timings)
            start = np.eye(4) if init is None else init
            return finish(
                source_cloud,
                target_cloud,
                start,
                self.refinement,
                self.config,
                timings,
                self.method,
                init_T_target_source=init,
            )


class IcpPointToPlane(_LocalMethod):
    """Point-to-plane ICP (Open3D) from init_T_target_source, correspondence distance config.refine_distance."""

    refinement = "point_to_plane"
    method = "icp"


class Gicp(_LocalMethod):
    """Generalized ICP (Open3D) from init_T_target_source, covariances from config.normal_radius neighbourhoods."""

    refinement = "gicp"
    method = "gicp"
