"""Registration metrics against hand-computed values."""

import numpy as np
import pytest

from predator_ros.geometry.metrics import (
    feature_match_recall,
    filtered_overlap_ratio,
    inlier_ratio,
    overlap_fraction,
    registration_recall,
    registration_success,
    relative_overlap_ecdf,
    relative_rotation_error_deg,
    relative_translation_error,
    summarize_registrations,
)
from predator_ros.geometry.transforms import from_xyz_rpy, make_transform


def test_rre_of_known_yaw_and_composition():
    R_gt = from_xyz_rpy(0, 0, 0, 0, 0, np.radians(30))[:3, :3]
    R_est = from_xyz_rpy(0, 0, 0, 0, 0, np.radians(37))[:3, :3]
    assert relative_rotation_error_deg(R_est, R_gt) == pytest.approx(7.0)
    # A 90 deg roll against identity, given as 4x4 matrices.
    assert relative_rotation_error_deg(from_xyz_rpy(1, 2, 3, np.pi / 2, 0, 0), np.eye(4)) == pytest.approx(90.0)
    assert relative_rotation_error_deg(R_gt, R_gt) == pytest.approx(0.0, abs=1e-6)


def test_rte_is_euclidean():
    assert relative_translation_error([1.0, 2.0, 2.0], [0.0, 0.0, 0.0]) == pytest.approx(3.0)


def test_kitti_success_thresholds_are_strict():
    T_gt = from_xyz_rpy(10, 0, 0, 0, 0, 0.2)
    assert registration_success(from_xyz_rpy(11.9, 0, 0, 0, 0, 0.2), T_gt)
    assert not registration_success(from_xyz_rpy(12.0, 0, 0, 0, 0, 0.2), T_gt)  # RTE = 2.0 is not < 2
    assert registration_success(from_xyz_rpy(10, 0, 0, 0, 0, 0.2 + np.radians(4.9)), T_gt)
    assert not registration_success(from_xyz_rpy(10, 0, 0, 0, 0, 0.2 + np.radians(5.1)), T_gt)
    assert registration_success(from_xyz_rpy(10.5, 0, 0, 0, 0, 0.2), T_gt, max_rte=0.6)
    assert not registration_success(from_xyz_rpy(10.5, 0, 0, 0, 0, 0.2), T_gt, max_rte=0.4)


def test_recall_and_mean_errors_over_successes_only():
    T_gt = [np.eye(4)] * 4
    T_est = [
        make_transform(translation=[0.1, 0, 0]),
        make_transform(translation=[0.3, 0, 0]),
        make_transform(translation=[5.0, 0, 0]),
        from_xyz_rpy(0, 0, 0, 0, 0, np.radians(90)),
    ]
    summary = summarize_registrations(T_est, T_gt)
    assert summary.recall == pytest.approx(0.5)
    assert summary.num_successful == 2 and summary.num_pairs == 4
    assert summary.mean_rte == pytest.approx(0.2)
    assert summary.mean_rre_deg == pytest.approx(0.0, abs=1e-6)
    assert registration_recall(T_est, T_gt) == pytest.approx(0.5)
    assert np.isnan(summarize_registrations(T_est[2:], T_gt[2:]).mean_rte)
    with pytest.raises(ValueError):
        registration_recall(T_est, T_gt[:2])


def test_inlier_ratio_counts_residuals_below_tau1():
    T_gt = make_transform(translation=[1.0, 0.0, 0.0])
    src = np.zeros((4, 3))
    tgt = np.array([[1.0, 0, 0], [1.5, 0, 0], [1.0, 0.59, 0], [3.0, 0, 0]])
    # Residuals: 0, 0.5, 0.59, 2.0 -> 3 of 4 below the 0.6 m default.
    assert inlier_ratio(src, tgt, T_gt) == pytest.approx(0.75)
    assert inlier_ratio(src, tgt, T_gt, tau1=0.1) == pytest.approx(0.25)
    assert inlier_ratio(np.zeros((0, 3)), np.zeros((0, 3)), T_gt) == 0.0
    with pytest.raises(ValueError):
        inlier_ratio(src, tgt[:3], T_gt)


def test_feature_match_recall_is_strictly_above_tau2():
    assert feature_match_recall([0.01, 0.05, 0.051, 0.5]) == pytest.approx(0.5)
    assert feature_match_recall([0.2, 0.3], tau2=0.25) == pytest.approx(0.5)
    assert feature_match_recall([]) == 0.0


def test_ecdf_counts_values_strictly_below_x():
    x, F = relative_overlap_ecdf([0.3, 0.1, 0.2, 0.2])
    np.testing.assert_allclose(x, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(F, [0.0, 0.25, 0.75])
    _, F_at = relative_overlap_ecdf([0.3, 0.1, 0.2, 0.2], at=[0.0, 0.25, 1.0])
    np.testing.assert_allclose(F_at, [0.0, 0.75, 1.0])
    with pytest.raises(ValueError):
        relative_overlap_ecdf([])


def test_overlap_fraction_and_filtering_by_score():
    source = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    target = np.array([[5.0, 0, 0], [6.0, 0, 0]])
    T = make_transform(translation=[5.0, 0, 0])  # source points 0 and 1 land on the target
    assert overlap_fraction(source, target, T, tolerance=0.1) == pytest.approx(0.5)
    scores = np.array([0.9, 0.6, 0.2, 0.4])  # the filter keeps exactly the overlapping points
    assert filtered_overlap_ratio(source, target, T, scores, np.ones(2), tolerance=0.1) == pytest.approx(1.0)
    assert filtered_overlap_ratio(source, target, T, np.zeros(4), np.ones(2), tolerance=0.1) == 0.0
    with pytest.raises(ValueError):
        filtered_overlap_ratio(source, target, T, scores[:3], np.ones(2), tolerance=0.1)
