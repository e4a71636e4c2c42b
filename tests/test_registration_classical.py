"""Classical baselines (Open3D) recover known poses on a constructed high-overlap street pair."""

import numpy as np
import pytest
from registration_scene import scan_pair

from predator_ros.data.synthetic import plan_drive
from predator_ros.geometry.metrics import registration_success, relative_rotation_error_deg
from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.registration import STAGES, FpfhRansac, Gicp, IcpPointToPlane, RegistrationConfig, register
from predator_ros.registration.preprocess import as_open3d, voxelise
from predator_ros.registration.refine import evaluate, refine


def pose_error(T_est, T_gt):
    return np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3]), relative_rotation_error_deg(T_est, T_gt)


@pytest.fixture(scope="module")
def near_pair():
    return scan_pair(seed=0, offset=(5.0, 1.5), yaw=0.0, max_range=20.0)


@pytest.fixture(scope="module")
def turned_pair():
    return scan_pair(seed=1, offset=(4.0, -2.0), yaw=np.radians(135), max_range=20.0)


def perturbed(T, seed=0):
    return T @ from_xyz_rpy(0.6, -0.4, 0.1, 0.01, -0.01, np.radians(4))


@pytest.mark.parametrize("method", [IcpPointToPlane, Gicp])
def test_local_methods_converge_from_a_near_guess(near_pair, method):
    source, target, T_gt = near_pair
    result = method().register(source, target, init_T_target_source=perturbed(T_gt))
    rte, rre = pose_error(result.T_target_source, T_gt)
    assert rte < 0.05 and rre < 0.2
    assert result.fitness > 0.7 and result.rmse < 0.2
    assert result.correspondences.shape == (0, 2) and result.num_inliers == 0
    assert result.source_overlap is None and result.target_matchability is None
    assert set(result.timings) == set(STAGES) and result.timings["refine"] > 0
    assert np.array_equal(result.init_T_target_source, perturbed(T_gt))


def test_icp_from_identity_fails_on_a_large_yaw(turned_pair):
    """The reason for global methods: ICP is local."""
    source, target, T_gt = turned_pair
    result = IcpPointToPlane().register(source, target)
    assert not registration_success(result.T_target_source, T_gt)


def test_fpfh_ransac_recovers_a_large_yaw_from_identity(turned_pair):
    source, target, T_gt = turned_pair
    config = RegistrationConfig(mutual=True, refinement="none")
    result = FpfhRansac(config).register(source, target)
    rte, rre = pose_error(result.T_target_source, T_gt)
    assert rte < 0.3 and rre < 1.0  # RANSAC alone
    assert result.num_inliers >= 50 and 0 < result.inlier_ratio <= 1
    assert result.correspondences.shape[1] == 2 and len(result.correspondences) > result.num_inliers
    assert result.correspondences[:, 0].max() < len(result.source_points)
    assert result.correspondences[:, 1].max() < len(result.target_points)
    for stage in ("preprocess", "encode", "correspond", "ransac"):
        assert result.timings[stage] > 0
    assert result.timings["total"] >= sum(v for k, v in result.timings.items() if k != "total")

    refined = register(source, target, method="fpfh_ransac")  # default: mutual + point-to-plane
    assert registration_success(refined.T_target_source, T_gt)
    assert pose_error(refined.T_target_source, T_gt)[0] < 0.05


def test_fpfh_ransac_registers_a_generated_kitti_10m_pair():
    """A ray-cast HDL-64 drive (occlusion, range noise), the paper's 10 m KITTI pair spacing."""
    drive = plan_drive(seed=7, num_scans=12, style="grid")
    source, target = drive.scan(0)[:, :3], drive.scan(10)[:, :3]
    T_gt = invert(drive.poses_world[10]) @ drive.poses_world[0]
    assert np.linalg.norm(T_gt[:3, 3]) > 8.0
    result = FpfhRansac().register(source, target)
    assert registration_success(result.T_target_source, T_gt)
    rte, rre = pose_error(result.T_target_source, T_gt)
    assert rte < 0.1 and rre < 0.3  # after point-to-plane refinement (measured: 4 mm, 0.02 deg)
    assert result.inlier_ratio > 0.03 and result.fitness > 0.3


@pytest.mark.parametrize("method", ["point_to_plane", "gicp"])
def test_refinement_improves_a_perturbed_pose(near_pair, method):
    source, target, T_gt = near_pair
    config = RegistrationConfig()
    source_cloud = as_open3d(voxelise(source, "source", config))
    target_cloud = as_open3d(voxelise(target, "target", config))
    start = perturbed(T_gt)
    T = refine(source_cloud, target_cloud, start, method, config)
    assert pose_error(T, T_gt)[0] < 0.2 * pose_error(start, T_gt)[0]
    assert pose_error(T, T_gt)[1] < 0.2 * pose_error(start, T_gt)[1]
    fitness_before, _ = evaluate(source_cloud, target_cloud, start, 0.3)
    fitness_after, rmse_after = evaluate(source_cloud, target_cloud, T, 0.3)
    assert fitness_after > fitness_before + 0.1 and rmse_after < 0.15
    assert np.array_equal(refine(source_cloud, target_cloud, start, "none", config), start)


def test_result_repr_is_short_and_readable(near_pair):
    source, target, T_gt = near_pair
    result = IcpPointToPlane().register(source, target, init_T_target_source=T_gt)
    text = repr(result)
    assert text.startswith("RegistrationResult(icp)")
    assert 4 <= len(text.splitlines()) <= 8
    x, y, z = result.translation
    assert f"[{x:.3f}, {y:.3f}, {z:.3f}] m" in text
    assert "rotation angle" in text and "fitness" in text and "ms" in text
