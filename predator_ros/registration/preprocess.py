"""Shared preprocessing: validated, voxelised clouds as Open3D objects with normals.

Every method, learned or classical, goes through these functions, so comparisons differ only in
how correspondences are found.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.validation import require_points, validate_cloud


def voxelise(points, name: str, config: RegistrationConfig) -> np.ndarray:
    """Validate a raw (N, 3) cloud, voxelise it at config.voxel_size and check it is big enough."""
    points = validate_cloud(points, name, config.min_points)
    voxels = voxel_downsample(points, config.voxel_size)
    require_points(len(voxels), config.min_points, name, f"after {config.voxel_size} m voxelisation")
    return voxels


def as_open3d(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))


def search_param(config: RegistrationConfig) -> o3d.geometry.KDTreeSearchParamHybrid:
    """Neighbourhood for normals and GICP covariances: radius 2.5 V, capped in count for speed."""
    return o3d.geometry.KDTreeSearchParamHybrid(radius=config.normal_radius, max_nn=config.normal_max_nn)


def ensure_normals(cloud: o3d.geometry.PointCloud, config: RegistrationConfig) -> None:
    """Estimate normals once, oriented towards the origin.

    For scans in the sensor frame the origin is the sensor, so orientation is consistent between
    clouds whatever their relative pose; FPFH depends on it, point-to-plane ICP does not.
    """
    if not cloud.has_normals():
        cloud.estimate_normals(search_param(config))
        cloud.orient_normals_towards_camera_location(np.zeros(3))
