"""PREDATOR pipeline plumbing with a randomly initialised model (fixed seed).

Accuracy needs trained weights; the test with the shipped weights belongs with them (issue 5).
"""

import numpy as np
import pytest
import torch
from registration_scene import scan_pair

from predator_ros.model import ModelConfig, PredatorModel, save_checkpoint
from predator_ros.registration import STAGES, PredatorRegistration, RegistrationConfig, RegistrationInputError, register


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return PredatorModel(ModelConfig.cpu_lean())


@pytest.fixture(scope="module")
def pair():
    source, target, _ = scan_pair(seed=3, offset=(3.0, 1.0), max_range=10.0)
    return source, target


@pytest.fixture(scope="module")
def registrar(model):
    return PredatorRegistration(model=model, config=RegistrationConfig(num_samples=300))


@pytest.fixture(scope="module")
def result(registrar, pair):
    return registrar.register(*pair)


@pytest.fixture(scope="module")
def encoded(registrar, pair):
    return registrar.encode(pair[0]), registrar.encode(pair[1])


def test_result_shapes_and_ranges(result):
    T = result.T_target_source
    assert T.shape == (4, 4) and T.dtype == np.float64
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6) and np.allclose(T[3], [0, 0, 0, 1])
    assert result.method == "predator/prob_om"
    for points, overlap, matchability in (
        (result.source_points, result.source_overlap, result.source_matchability),
        (result.target_points, result.target_overlap, result.target_matchability),
    ):
        assert points.ndim == 2 and points.shape[1] == 3 and len(points) >= 100
        assert overlap.shape == matchability.shape == (len(points),)
        assert overlap.min() >= 0 and overlap.max() <= 1 and matchability.min() >= 0 and matchability.max() <= 1
    corr = result.correspondences
    assert corr.ndim == 2 and corr.shape[1] == 2 and corr.dtype.kind == "i" and len(corr) > 0
    assert corr[:, 0].max() < len(result.source_points) and corr[:, 1].max() < len(result.target_points)
    assert len(np.unique(corr[:, 0])) <= 300 and len(np.unique(corr[:, 1])) <= 300  # num_samples per cloud
    assert 0 <= result.num_inliers <= len(corr)
    assert result.inlier_ratio == pytest.approx(result.num_inliers / len(corr))
    assert 0 <= result.fitness <= 1 and result.rmse >= 0


def test_timings_cover_every_stage(result):
    assert tuple(result.timings) == STAGES
    for stage in ("preprocess", "encode", "match", "sample", "correspond", "ransac", "refine"):
        assert result.timings[stage] > 0, stage
    assert result.timings["total"] >= sum(v for k, v in result.timings.items() if k != "total")


def test_cached_tier_equals_one_shot(registrar, pair, result, encoded):
    cached = registrar.register_encoded(*encoded)
    # Open3D's ICP sums in parallel, so the refined pose may differ in the last bits.
    assert np.allclose(cached.T_target_source, result.T_target_source, rtol=0, atol=1e-9)
    assert np.array_equal(cached.correspondences, result.correspondences)
    assert np.array_equal(cached.source_overlap, result.source_overlap)
    assert cached.num_inliers == result.num_inliers
    assert cached.timings["encode"] == 0.0 and cached.timings["match"] > 0
    from_pair = registrar.register_encoded(*registrar.encode_pair(*pair))  # both clouds encoded at once
    assert np.array_equal(from_pair.correspondences, cached.correspondences)
    assert np.allclose(from_pair.T_target_source, cached.T_target_source, rtol=0, atol=1e-9)
    again = registrar.register(*pair)  # the seed makes repeated calls identical
    assert np.array_equal(again.correspondences, result.correspondences)
    assert np.allclose(again.T_target_source, result.T_target_source, rtol=0, atol=1e-9)
    unrefined = RegistrationConfig(num_samples=300, refinement="none")
    first, second = (
        PredatorRegistration(model=registrar.model, config=unrefined).register_encoded(*encoded) for _ in range(2)
    )
    assert np.array_equal(first.T_target_source, second.T_target_source)  # RANSAC is exactly repeatable


def test_match_then_solve_is_register_encoded(registrar, encoded, result):
    matched = registrar.match(*encoded)
    solved = registrar.solve(matched)
    assert np.array_equal(solved.correspondences, result.correspondences)
    assert np.allclose(solved.T_target_source, result.T_target_source, rtol=0, atol=1e-9)
    assert solved.num_inliers == result.num_inliers and solved.timings["match"] == 0.0
    robin = PredatorRegistration(model=registrar.model, config=registrar.config.replace(estimator="robin_gnc"))
    other = robin.solve(matched)  # same network output and correspondences, another robust estimator
    assert np.array_equal(other.correspondences, result.correspondences)
    assert other.inlier_ratio == pytest.approx(other.num_inliers / len(other.correspondences))


def test_sampling_modes_use_the_scores(model, encoded, result):
    topk = PredatorRegistration(
        model=model, config=RegistrationConfig(num_samples=50, sampling="topk", refinement="none")
    ).register_encoded(*encoded)
    scores = result.source_overlap * result.source_matchability  # same model and clouds
    assert set(np.unique(topk.correspondences[:, 0])) <= set(np.argsort(-scores)[:50])
    rand = PredatorRegistration(
        model=model, config=RegistrationConfig(num_samples=50, sampling="rand", seed=1)
    ).register_encoded(*encoded)
    assert rand.method == "predator/rand" and len(np.unique(rand.correspondences[:, 0])) <= 50
    mutual, union = (
        PredatorRegistration(model=model, config=RegistrationConfig(num_samples=300, mutual=mutual)).register_encoded(
            *encoded
        )
        for mutual in (True, False)
    )
    assert 0 < len(mutual.correspondences) < len(union.correspondences)


def test_init_is_kept_but_not_used(registrar, pair, result):
    init = np.eye(4)
    init[:3, 3] = [100.0, 0.0, 0.0]
    with_init = registrar.register(*pair, init_T_target_source=init)
    assert np.allclose(with_init.T_target_source, result.T_target_source, rtol=0, atol=1e-9)
    assert np.array_equal(with_init.init_T_target_source, init)


def test_too_few_voxels_after_the_model_voxelises(registrar, pair):
    one_voxel = np.random.default_rng(0).uniform(0.0, 0.2, size=(500, 3))
    with pytest.raises(RegistrationInputError, match="after 0.3 m voxelisation"):
        registrar.encode(one_voxel)
    far = pair[0] + [500.0, 0.0, 0.0]  # everything beyond the model's crop range
    with pytest.raises(RegistrationInputError, match="source: 0 points within"):
        registrar.register(far, pair[1])
    with pytest.raises(RegistrationInputError, match="target: 0 points within"):  # raised on the second thread
        registrar.register(pair[0], far)


def test_weights_file_and_convenience_function(model, pair, result, tmp_path):
    path = tmp_path / "random.pt"
    save_checkpoint(path, model)
    loaded = register(*pair, method="predator", weights=path, device="cpu", config=RegistrationConfig(num_samples=300))
    assert np.array_equal(loaded.correspondences, result.correspondences)
    assert np.allclose(loaded.T_target_source, result.T_target_source, rtol=0, atol=1e-9)
