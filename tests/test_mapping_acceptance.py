"""Loop acceptance: each signal can reject on its own, with a reason naming it; drift-scaled tolerance."""

import dataclasses

import numpy as np
import pytest

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.mapping.acceptance import decide, odometry_tolerance
from predator_ros.mapping.config import AcceptanceConfig
from predator_ros.registration.result import RegistrationResult

CONFIG = AcceptanceConfig(min_overlap=0.1, min_inliers=30, min_inlier_ratio=0.05, min_fitness=0.05, max_rmse=0.5,
                          translation_drift=0.05, rotation_drift_deg=0.05, min_translation_tolerance=1.0,
                          min_rotation_tolerance_deg=5.0, max_translation_tolerance=20.0,
                          max_rotation_tolerance_deg=45.0)
T_TRUE = from_xyz_rpy(4.0, -2.0, 0.1, 0.0, 0.0, np.radians(170))


def _result(**changes) -> RegistrationResult:
    good = RegistrationResult(T_target_source=T_TRUE, source_points=np.zeros((100, 3)),
                              target_points=np.zeros((100, 3)), correspondences=np.zeros((400, 2), np.int64),
                              num_inliers=120, inlier_ratio=0.3, fitness=0.4, rmse=0.12, method="predator",
                              source_overlap=np.full(100, 0.3), target_overlap=np.full(100, 0.25))
    return dataclasses.replace(good, **changes)


def test_good_loop_accepted_with_reason_and_signals():
    decision = decide(_result(), T_TRUE, path_length=80.0, config=CONFIG)
    assert decision.accepted and decision.failed == ()
    assert decision.reason.startswith("accepted: overlap 0.30/0.25, 120 inliers")
    assert decision.signals["source_overlap"] == pytest.approx(0.3)
    assert decision.signals["allowed_translation"] == pytest.approx(4.0)  # 5 % of 80 m


@pytest.mark.parametrize("changes, failed, reason", [
    ({"source_overlap": np.full(100, 0.05)}, "source_overlap", "source_overlap 0.05 < 0.10"),
    ({"target_overlap": np.full(100, 0.02)}, "target_overlap", "target_overlap 0.02 < 0.10"),
    ({"num_inliers": 12}, "num_inliers", "num_inliers 12 < 30"),
    ({"inlier_ratio": 0.03}, "inlier_ratio", "inlier_ratio 0.030 < 0.050"),
    ({"fitness": 0.01}, "fitness", "fitness 0.010 < 0.050"),
    ({"rmse": 0.9}, "rmse", "rmse 0.900 m > 0.500 m"),
    ({"rmse": float("nan")}, "rmse", "rmse nan m"),
])
def test_each_signal_rejects_alone(changes, failed, reason):
    decision = decide(_result(**changes), T_TRUE, path_length=80.0, config=CONFIG)
    assert not decision.accepted and decision.failed == (failed,)
    assert decision.reason.startswith("rejected: ") and reason in decision.reason


def test_several_failures_are_all_listed():
    decision = decide(_result(num_inliers=3, rmse=2.0), T_TRUE, 80.0, CONFIG)
    assert decision.failed == ("num_inliers", "rmse")
    assert "num_inliers 3 < 30; rmse 2.000 m > 0.500 m" in decision.reason


def test_missing_overlap_prediction_is_skipped_not_failed():
    decision = decide(_result(source_overlap=None, target_overlap=None), T_TRUE, 80.0, CONFIG)
    assert decision.accepted and np.isnan(decision.signals["source_overlap"])


def test_odometry_consistency_scales_with_path_length():
    T_odometry = from_xyz_rpy(4.0 + 3.0, -2.0, 0.1, 0.0, 0.0, np.radians(170))  # odometry 3 m off
    short = decide(_result(), T_odometry, path_length=40.0, config=CONFIG)  # allows 2 m
    assert not short.accepted and short.failed == ("odometry_translation",)
    assert "3.00 m from odometry > 2.00 m allowed after 40 m" in short.reason
    assert decide(_result(), T_odometry, path_length=100.0, config=CONFIG).accepted  # allows 5 m
    turned = from_xyz_rpy(4.0, -2.0, 0.1, 0.0, 0.0, np.radians(170 - 8))
    assert decide(_result(), turned, 40.0, CONFIG).failed == ("odometry_rotation",)  # 8 > 5 deg
    unchecked = dataclasses.replace(CONFIG, odometry_check=False)
    assert decide(_result(), T_odometry, 40.0, unchecked).accepted


def test_tolerance_floor_and_cap():
    assert odometry_tolerance(0.0, CONFIG) == (1.0, 5.0)
    assert odometry_tolerance(200.0, CONFIG) == (10.0, 10.0)
    assert odometry_tolerance(1e5, CONFIG) == (20.0, 45.0)


def test_non_finite_transform_rejected():
    bad = np.full((4, 4), np.nan)
    decision = decide(_result(T_target_source=bad), T_TRUE, 80.0, CONFIG)
    assert not decision.accepted and decision.failed == ("transform",)
