"""Loop acceptance: evidence decides, each signal can reject on its own with a reason naming it; odometry
never vetoes a prior-free estimate and bounds only the from-prior (ICP) hypothesis."""

import dataclasses

import numpy as np
import pytest

from predator_ros.geometry.transforms import from_xyz_rpy, invert, transform_points
from predator_ros.mapping.acceptance import (
    FROM_PRIOR,
    PRIOR_FREE,
    Hypotheses,
    decide,
    horizontal,
    odometry_tolerance,
    overlap_agreement,
    structure_masks,
)
from predator_ros.mapping.config import AcceptanceConfig
from predator_ros.registration.result import RegistrationResult

CONFIG = AcceptanceConfig(
    min_overlap=0.1,
    min_inliers=30,
    min_inlier_ratio=0.05,
    min_overlap_agreement=0.3,
    agreement_distance=0.6,
    min_fitness=0.05,
    max_rmse=0.5,
    translation_drift=0.05,
    rotation_drift_deg=0.05,
    min_translation_tolerance=1.0,
    min_rotation_tolerance_deg=5.0,
    max_translation_tolerance=20.0,
    max_rotation_tolerance_deg=45.0,
)
T_TRUE = from_xyz_rpy(4.0, -2.0, 0.1, 0.0, 0.0, np.radians(170))
RNG = np.random.default_rng(0)
SOURCE = RNG.uniform(-20, 20, (400, 3))
# Half of the source overlaps the target (the first 200 points, seen from the target frame); the network
# predicts exactly that half.
TARGET = np.vstack([transform_points(T_TRUE, SOURCE[:200]), RNG.uniform(60, 100, (200, 3))])
PREDICTED = np.r_[np.full(200, 0.9), np.full(200, 0.05)]
CORRESPONDENCES = np.stack([np.arange(400), np.arange(400)], axis=1)  # 200 right, 200 wrong


def _result(**changes) -> RegistrationResult:
    good = RegistrationResult(
        T_target_source=T_TRUE,
        source_points=SOURCE,
        target_points=TARGET,
        correspondences=CORRESPONDENCES,
        num_inliers=200,
        inlier_ratio=0.5,
        fitness=0.4,
        rmse=0.12,
        method="predator",
        source_overlap=PREDICTED,
        target_overlap=PREDICTED,
    )
    return dataclasses.replace(good, **changes)


def _icp(T: np.ndarray, **changes) -> RegistrationResult:
    """A local result (no correspondences), as ICP started at the prior returns it."""
    return dataclasses.replace(
        _result(
            T_target_source=T,
            correspondences=np.zeros((0, 2), np.int64),
            num_inliers=0,
            inlier_ratio=0.0,
            method="icp",
            source_overlap=None,
            target_overlap=None,
        ),
        **changes,
    )


def test_good_loop_accepted_with_reason_and_signals():
    decision = decide(_result(), T_TRUE, path_length=80.0, config=CONFIG)
    assert decision.accepted and decision.failed == () and decision.hypothesis == PRIOR_FREE
    assert decision.reason.startswith("accepted: prior_free estimate, overlap 0.48/0.48, agreement 0.95, 200 inliers")
    assert decision.signals["source_overlap"] == pytest.approx(0.475)
    assert decision.signals["allowed_translation"] == pytest.approx(4.0)  # 5 % of 80 m


@pytest.mark.parametrize(
    "changes, failed, reason",
    [
        ({"source_overlap": np.full(400, 0.05)}, "source_overlap", "source_overlap 0.05 < 0.10"),
        ({"target_overlap": np.full(400, 0.02)}, "target_overlap", "target_overlap 0.02 < 0.10"),
        ({"num_inliers": 25}, "num_inliers", "num_inliers 25 < 30"),
        ({"fitness": 0.01}, "fitness", "fitness 0.010 < 0.050"),
        ({"rmse": 0.9}, "rmse", "rmse 0.900 m > 0.500 m"),
        ({"rmse": float("nan")}, "rmse", "rmse nan m"),
    ],
)
def test_each_signal_rejects_alone(changes, failed, reason):
    decision = decide(_result(**changes), T_TRUE, path_length=80.0, config=CONFIG)
    assert not decision.accepted and decision.failed == (failed,)
    assert decision.reason.startswith("rejected: ") and reason in decision.reason


def test_inlier_ratio_is_the_inliers_share_of_the_correspondences():
    decision = decide(_result(num_inliers=15), T_TRUE, 80.0, CONFIG.replace(min_inliers=10))
    assert not decision.accepted and decision.failed == ("inlier_ratio",)
    assert "inlier_ratio 0.037 < 0.050" in decision.reason


def test_a_pose_the_overlap_head_disagrees_with_is_rejected():
    # The pose fits the points the network predicts NOT to overlap (a repetitive structure elsewhere).
    scores = np.r_[np.full(200, 0.05), np.full(200, 0.9)]
    decision = decide(_result(source_overlap=scores, target_overlap=scores), T_TRUE, 80.0, CONFIG)
    assert not decision.accepted and decision.failed == ("overlap_agreement",)
    assert "overlap_agreement 0.05 < 0.30" in decision.reason


def test_several_failures_are_all_listed():
    decision = decide(_result(num_inliers=25, rmse=2.0), T_TRUE, 80.0, CONFIG)
    assert decision.failed == ("num_inliers", "rmse")
    assert "num_inliers 25 < 30; rmse 2.000 m > 0.500 m" in decision.reason


def test_missing_overlap_prediction_is_skipped_not_failed():
    decision = decide(_result(source_overlap=None, target_overlap=None), T_TRUE, 80.0, CONFIG)
    assert decision.accepted and np.isnan(decision.signals["source_overlap"])
    # Without an overlap head every point weighs alike: half of each cloud has a partner.
    assert decision.signals["overlap_agreement"] == pytest.approx(0.5, abs=0.05)


def test_large_drift_loop_is_accepted_on_evidence():
    # Odometry puts the source 15 m and 25 deg away from where the geometry says it is.
    T_odometry = T_TRUE @ from_xyz_rpy(15.0, 0.0, 0.0, 0.0, 0.0, np.radians(25))
    decision = decide(_result(), T_odometry, path_length=40.0, config=CONFIG)
    assert decision.accepted and decision.hypothesis == PRIOR_FREE
    assert decision.signals["translation_deviation"] == pytest.approx(15.0)
    assert decision.signals["rotation_deviation_deg"] == pytest.approx(25.0)


def test_icp_from_the_prior_is_the_fallback_within_the_drift_tolerance():
    T_odometry = T_TRUE @ from_xyz_rpy(0.5, 0.0, 0.0, 0.0, 0.0, 0.0)  # good odometry
    weak = _result(num_inliers=25)  # the global estimate found too little
    decision = decide(Hypotheses(weak, _icp(T_TRUE)), T_odometry, 80.0, CONFIG)
    assert decision.accepted and decision.hypothesis == FROM_PRIOR
    assert decision.reason.startswith("accepted: from_prior estimate")
    # Its evidence is counted with the global estimate's correspondences and overlap scores.
    assert decision.signals["num_inliers"] == 200 and decision.signals["overlap_agreement"] == pytest.approx(
        180 / 190, abs=0.01
    )
    assert np.allclose(decision.result.T_target_source, T_TRUE) and decision.result.source_overlap is PREDICTED
    assert decision.signals["other_hypothesis"]["name"] == PRIOR_FREE


def test_a_prior_free_estimate_that_passes_wins_over_icp():
    wrong = T_TRUE @ from_xyz_rpy(3.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    decision = decide(Hypotheses(_result(), _icp(wrong)), wrong, 80.0, CONFIG)
    assert (
        decision.accepted and decision.hypothesis == PRIOR_FREE and np.allclose(decision.result.T_target_source, T_TRUE)
    )


def test_icp_that_left_the_drift_tolerance_is_rejected():
    T_odometry = T_TRUE @ from_xyz_rpy(3.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # 3 m off; 40 m allow 2 m
    decision = decide(Hypotheses(_result(num_inliers=25), _icp(T_TRUE)), T_odometry, 40.0, CONFIG)
    assert not decision.accepted
    assert set(decision.failed) == {"num_inliers", "odometry_translation"}
    assert "prior_free: num_inliers 25 < 30" in decision.reason
    assert "from_prior: 3.00 m from odometry > 2.00 m allowed after 40 m" in decision.reason


def test_icp_converged_on_the_wrong_structure_is_rejected():
    # A bad prior: ICP converges 5 m off, near the prior, where the predicted overlap finds no partners.
    wrong = T_TRUE @ from_xyz_rpy(5.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    decision = decide(Hypotheses(_result(num_inliers=25), _icp(wrong, fitness=0.3)), wrong, 200.0, CONFIG)
    assert not decision.accepted and "overlap_agreement" in decision.failed


def test_icp_alone_is_judged_as_the_from_prior_hypothesis():
    decision = decide(_icp(T_TRUE), invert(invert(T_TRUE)), 80.0, CONFIG)
    assert decision.accepted and decision.hypothesis == FROM_PRIOR and decision.signals["num_inliers"] == 0


def test_tolerance_floor_and_cap():
    assert odometry_tolerance(0.0, CONFIG) == (1.0, 5.0)
    assert odometry_tolerance(200.0, CONFIG) == (10.0, 10.0)
    assert odometry_tolerance(1e5, CONFIG) == (20.0, 45.0)


def test_non_finite_transform_rejected():
    bad = np.full((4, 4), np.nan)
    decision = decide(_result(T_target_source=bad), T_TRUE, 80.0, CONFIG)
    assert not decision.accepted and decision.failed == ("transform",)


def test_horizontal_surfaces_are_found_in_each_clouds_own_frame_once_for_every_pose():
    """decide() finds the source's ground once, in the source frame, for both hypotheses: for a car's poses
    (about a vertical axis) that is the ground of the moved cloud, so the agreement does not change."""
    rng = np.random.default_rng(3)
    ground = np.c_[rng.uniform(-20, 20, (300, 2)), rng.normal(0, 0.01, 300)]
    wall = np.c_[rng.uniform(-20, 20, 300), np.full(300, 5.0) + rng.normal(0, 0.01, 300), rng.uniform(0, 4, 300)]
    source = np.vstack([ground, wall])
    reference = _result(
        source_points=source, target_points=transform_points(T_TRUE, source), source_overlap=None, target_overlap=None
    )
    structure = structure_masks(reference)
    assert structure[0][:300].mean() < 0.1 and structure[0][300:].mean() > 0.9  # the ground is left out
    for T in (T_TRUE, from_xyz_rpy(1.0, 2.0, 0.0, 0.0, 0.0, np.radians(-60))):
        assert np.array_equal(~horizontal(transform_points(T, source)), structure[0])  # what it was found on before
    assert overlap_agreement(T_TRUE, reference, 0.6, structure)[0] > 0.9  # the walls meet under the true pose
