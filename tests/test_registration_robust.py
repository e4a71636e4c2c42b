"""Robust estimators on given correspondences: ROBIN + GNC (KISS-Matcher) next to Open3D RANSAC.

A real generated pair (the repository's LiDAR simulator, two scans 12 m apart, the source turned by
a further 120 deg), voxelised; correspondences are true nearest neighbours under the ground truth,
of which 85 % are replaced by random target points.
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from predator_ros.data.synthetic import plan_drive
from predator_ros.geometry.metrics import relative_rotation_error_deg
from predator_ros.geometry.transforms import from_xyz_rpy, invert, transform_points
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.registration import RegistrationConfig
from predator_ros.registration.pipeline import solve_correspondences
from predator_ros.registration.preprocess import as_open3d
from predator_ros.registration.result import empty_timings
from predator_ros.registration.robust import estimate

OUTLIER_SHARE = 0.85


@pytest.fixture(scope="module")
def pair():
    drive = plan_drive(4242, 20, "suburb", 32, 1.5, 0)
    turn = from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, np.radians(120.0))  # source frame rotated in place
    T_target_source = invert(drive.poses_world[8]) @ drive.poses_world[0] @ invert(turn)
    source = voxel_downsample(transform_points(turn, drive.scan(0)[:, :3]), 0.3)
    target = voxel_downsample(drive.scan(8)[:, :3], 0.3)
    distance, nearest = cKDTree(target).query(transform_points(T_target_source, source), k=1)
    matched = np.flatnonzero(distance < 0.2)
    rng = np.random.default_rng(0)
    correspondences = np.stack([matched, nearest[matched]], axis=1)[rng.permutation(len(matched))[:1500]]
    outliers = rng.random(len(correspondences)) < OUTLIER_SHARE
    correspondences[outliers, 1] = rng.integers(0, len(target), outliers.sum())
    return source, target, T_target_source, correspondences


def _errors(T, T_gt):
    return np.linalg.norm(T[:3, 3] - T_gt[:3, 3]), relative_rotation_error_deg(T, T_gt)


def test_robin_gnc_recovers_the_transform_of_a_generated_pair(pair):
    source, target, T_gt, correspondences = pair
    config = RegistrationConfig(estimator="robin_gnc")
    T, inliers = estimate(source, target, correspondences, config)
    rte, rre = _errors(T, T_gt)
    assert rte < 0.15 and rre < 0.5, (rte, rre)
    # inliers are the correspondences within ransac_distance under the returned pose, nothing else
    source_rows, target_rows = source[correspondences[:, 0]], target[correspondences[:, 1]]
    residual = np.linalg.norm(transform_points(T, source_rows) - target_rows, axis=1)
    assert np.array_equal(inliers, residual < config.ransac_distance)
    true_inliers = np.linalg.norm(transform_points(T_gt, source_rows) - target_rows, axis=1) < config.ransac_distance
    assert abs(int(inliers.sum()) - int(true_inliers.sum())) <= 0.02 * len(correspondences)
    T_again, _ = estimate(source, target, correspondences, config)
    assert np.array_equal(T, T_again)  # deterministic without a seed


def test_both_estimators_report_inliers_the_same_way(pair):
    source, target, T_gt, correspondences = pair
    results = {}
    for estimator in ("ransac", "robin_gnc"):
        config = RegistrationConfig(estimator=estimator, refinement="none")
        result = solve_correspondences(
            as_open3d(source), as_open3d(target), correspondences, config, empty_timings(), "test"
        )
        assert max(_errors(result.T_target_source, T_gt)) < 0.5, estimator
        assert result.inlier_ratio == pytest.approx(result.num_inliers / len(correspondences))
        results[estimator] = result.num_inliers
    assert abs(results["ransac"] - results["robin_gnc"]) <= 0.02 * len(correspondences)


def test_robin_gnc_without_enough_or_without_consistent_correspondences(pair):
    source, target, _, correspondences = pair
    config = RegistrationConfig(estimator="robin_gnc")
    T, inliers = estimate(source, target, correspondences[:2], config)
    assert np.array_equal(T, np.eye(4)) and not inliers.any()
    scrambled = np.stack([correspondences[:, 0], np.random.default_rng(1).permutation(correspondences[:, 1])], axis=1)
    _, inliers = estimate(source, target, scrambled, config)
    assert inliers.sum() < 0.05 * len(scrambled)


def test_estimator_and_noise_bound_are_validated():
    with pytest.raises(ValueError, match="estimator: 'teaser' is not one of"):
        RegistrationConfig(estimator="teaser")
    with pytest.raises(ValueError, match="robin_noise_bound"):
        RegistrationConfig(robin_noise_bound=0.0)
