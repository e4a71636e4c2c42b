"""Sampling modes, descriptor matching and RANSAC on constructed data (no network)."""

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from predator_ros.geometry.transforms import from_xyz_rpy, transform_points
from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.matching import match_features, nearest_neighbours_both_ways
from predator_ros.registration.robust import estimate
from predator_ros.registration.sampling import sample_indices


def inclusion_frequency(mode, scores, k, trials=400):
    rng = np.random.default_rng(0)
    counts = np.zeros(len(scores))
    for _ in range(trials):
        chosen = sample_indices(len(scores), k, mode, rng, scores)
        assert len(np.unique(chosen)) == len(chosen) == k
        counts[chosen] += 1
    return counts / trials


def test_prob_om_draws_in_proportion_to_score_and_never_zero_scores():
    scores = np.linspace(0.0, 1.0, 1000)
    freq = inclusion_frequency("prob_om", scores, k=20)
    assert freq[0] == 0.0  # score 0 is never drawn
    top, bottom = freq[900:].mean(), freq[1:100].mean()
    assert top > 8 * bottom  # mean scores 0.95 vs 0.05
    assert bottom > 0  # unlike topk, low-score points are still drawn sometimes


def test_prob_om_concentrates_on_high_overlap_points():
    rng = np.random.default_rng(1)
    overlap = np.where(np.arange(2000) < 200, 0.9, 0.05)  # 10% of points in the overlap
    matchability = rng.uniform(0.5, 1.0, 2000)
    # Score mass: 2/3 in the overlap, so about 60% of 100 draws (without replacement) land there.
    chosen = sample_indices(2000, 100, "prob_om", np.random.default_rng(2), overlap * matchability)
    assert np.mean(chosen < 200) > 0.5  # vs 0.1 for uniform sampling
    uniform = sample_indices(2000, 100, "rand", np.random.default_rng(2))
    assert np.mean(uniform < 200) < 0.2


def test_rand_is_uniform_and_ignores_scores():
    scores = np.linspace(0.0, 1.0, 1000)
    freq = inclusion_frequency("rand", scores, k=100)
    assert abs(freq.mean() - 0.1) < 1e-9
    assert abs(freq[:500].mean() - freq[500:].mean()) < 0.01
    assert freq.min() > 0.03 and freq.max() < 0.2


def test_topk_picks_the_highest_scores_in_descending_order():
    scores = np.random.default_rng(3).permutation(np.arange(500.0))
    chosen = sample_indices(500, 10, "topk", np.random.default_rng(0), scores)
    assert list(scores[chosen]) == [499.0 - i for i in range(10)]


def test_sampling_edge_cases():
    rng = np.random.default_rng(0)
    assert list(sample_indices(5, 10, "prob_om", rng, np.ones(5))) == [0, 1, 2, 3, 4]
    scores = np.zeros(100)
    scores[[3, 7, 11]] = 1.0
    assert list(sample_indices(100, 10, "prob_om", rng, scores)) == [3, 7, 11]
    assert len(sample_indices(100, 10, "prob_om", rng, np.zeros(100))) == 10  # uniform fallback
    with pytest.raises(ValueError, match="score"):
        sample_indices(100, 10, "topk", rng, None)
    with pytest.raises(ValueError, match="unknown"):
        sample_indices(100, 10, "best", rng, np.ones(100))


def test_nearest_neighbours_are_exact_both_ways():
    rng = np.random.default_rng(4)
    source = rng.normal(size=(2500, 33))  # more than one block of rows
    target = rng.normal(size=(1500, 33))
    squared = cdist(source, target, "sqeuclidean")
    source_to_target, target_to_source = nearest_neighbours_both_ways(source, target)
    assert np.mean(source_to_target == squared.argmin(1)) > 0.999  # float32 near-ties aside
    assert np.mean(target_to_source == squared.argmin(0)) > 0.999


def test_mutual_matching_recovers_a_permutation_and_union_is_symmetric():
    rng = np.random.default_rng(5)
    source = rng.normal(size=(400, 32))
    permutation = rng.permutation(400)
    target = source[permutation] + rng.normal(scale=0.01, size=(400, 32))
    mutual = match_features(source, target, mutual=True)
    assert len(mutual) == 400
    assert np.all(permutation[mutual[:, 1]] == mutual[:, 0])
    noisy = rng.normal(size=(300, 32))
    union = match_features(source, noisy, mutual=False)
    swapped = match_features(noisy, source, mutual=False)[:, ::-1]
    assert np.array_equal(union, np.unique(swapped, axis=0))
    mutual_noisy = match_features(source, noisy, mutual=True)
    assert len(mutual_noisy) < len(union)
    assert {tuple(p) for p in mutual_noisy} <= {tuple(p) for p in union}
    assert match_features(source[:0], target, mutual=True).shape == (0, 2)


def test_ransac_recovers_pose_from_mostly_outlier_correspondences():
    rng = np.random.default_rng(6)
    T = from_xyz_rpy(4.0, -3.0, 0.2, 0.02, -0.01, 2.5)
    source = rng.uniform(-20, 20, size=(1000, 3))
    target = transform_points(T, source) + rng.normal(scale=0.03, size=(1000, 3))
    correspondences = np.stack([np.arange(1000), np.arange(1000)], axis=1)
    outliers = rng.random(1000) < 0.8
    correspondences[outliers, 1] = rng.integers(0, 1000, outliers.sum())
    config = RegistrationConfig()
    T_est, inliers = estimate(source, target, correspondences, config)
    assert np.linalg.norm(T_est[:3, 3] - T[:3, 3]) < 0.02
    assert np.mean(inliers == ~outliers) > 0.99
    T_again, inliers_again = estimate(source, target, correspondences, config)
    assert np.array_equal(T_est, T_again) and np.array_equal(inliers, inliers_again)  # seeded
    T_none, inliers_none = estimate(source, target, correspondences[:2], config)
    assert np.array_equal(T_none, np.eye(4)) and not inliers_none.any()
