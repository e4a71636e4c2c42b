"""The assembled network: shapes, ranges, invariances, the cached encode/match split, devices."""

import numpy as np
import pytest
import torch
from registration_scene import scan_pair
from scipy.spatial import cKDTree

from predator_ros.model import Encoded, ModelConfig, PairOutput, PredatorModel

FIELDS = (
    "descriptors",
    "overlap",
    "matchability",
    "overlap_logits",
    "matchability_logits",
    "coarse_overlap",
    "coarse_cross_overlap",
)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return PredatorModel(ModelConfig.cpu_lean().replace(max_range=None))


@pytest.fixture(scope="module")
def clouds():
    source, target, _ = scan_pair(seed=2, offset=(4.0, 1.0), yaw=0.5, max_range=10.0)
    return source, target


@pytest.fixture(scope="module")
def output(model, clouds):
    with torch.inference_mode():
        return model(*clouds)


def assert_same(a: PairOutput, b: PairOutput, atol=0.0):
    for side in ("source", "target"):
        x, y = getattr(a, side), getattr(b, side)
        for name in FIELDS:
            u, v = getattr(x, name), getattr(y, name)
            assert u.shape == v.shape and torch.allclose(u, v, rtol=0, atol=atol), f"{side}.{name}"


def test_shapes_and_ranges(model, clouds, output):
    for side, cloud in zip((output.source, output.target), clouds):
        n, n_coarse = len(side.points), len(side.coarse_points)
        assert side.points.dtype == torch.float64 and side.points.shape == (n, 3) and 100 < n <= len(cloud)
        assert side.descriptors.shape == (n, model.cfg.final_dim)
        assert torch.allclose(side.descriptors.norm(dim=1), torch.ones(n), atol=1e-5)
        for name in ("overlap", "matchability"):
            scores = getattr(side, name)
            assert scores.shape == (n,) and torch.all((scores >= 0) & (scores <= 1))
            assert torch.allclose(scores, torch.sigmoid(getattr(side, name + "_logits")))
        assert side.coarse_points.shape == (n_coarse, 3) and 1 < n_coarse < n
        for scores in (side.coarse_overlap, side.coarse_cross_overlap):
            assert scores.shape == (n_coarse,) and torch.all((scores >= 0) & (scores <= 1))
        # Output points are voxelised input points (snapped to micrometres).
        assert np.all(cKDTree(cloud).query(side.points.numpy())[0] < 1e-6)
    assert not torch.allclose(output.source.descriptors[:10], output.source.descriptors[10:20])


def test_encode_then_match_equals_one_shot(model, clouds, output):
    with torch.inference_mode():
        encoded = [model.encode(c) for c in clouds]
        assert_same(model.match(*encoded), output)
        assert_same(model.match(*(e.compact() for e in encoded)), output)
        assert encoded[0].compact().pyramid is None and encoded[0].pyramid is not None
        # Swapping the roles swaps the outputs.
        swapped = model.match(encoded[1], encoded[0])
    assert torch.equal(swapped.source.descriptors, output.target.descriptors)


def test_encoded_is_cacheable_under_autograd(model, clouds):
    encoded = model.encode(clouds[0])
    assert isinstance(encoded, Encoded) and encoded.superpoint_features.requires_grad
    detached = encoded.detach()
    assert not detached.superpoint_features.requires_grad and not any(s.requires_grad for s in detached.skips)
    assert torch.equal(detached.superpoint_features, encoded.superpoint_features)


def test_outputs_invariant_to_translation_by_coarsest_cell(model, clouds, output):
    cell = model.cfg.voxel_size * 2 ** (model.cfg.num_levels - 1)
    source, target = clouds
    shift = cell * np.array([5.0, -3.0, 1.0])
    with torch.inference_mode():
        moved = model(source + shift, target - 2 * shift)
    assert_same(moved, output)
    assert torch.allclose(moved.source.points, output.source.points + torch.as_tensor(shift), atol=1e-9)
    assert torch.allclose(
        moved.target.coarse_points, output.target.coarse_points - torch.as_tensor(2 * shift), atol=1e-9
    )


def test_outputs_independent_of_input_order(model, clouds, output):
    rng = np.random.default_rng(0)
    source, target = clouds
    with torch.inference_mode():
        shuffled = model(source[rng.permutation(len(source))], target[rng.permutation(len(target))])
    assert_same(shuffled, output)
    assert torch.equal(shuffled.source.points, output.source.points)


def test_range_crop_and_bad_input():
    model = PredatorModel(ModelConfig.cpu_lean().replace(max_range=6.0))
    source, target = scan_pair(seed=2, max_range=10.0)[:2]
    with torch.inference_mode():
        out = model(torch.as_tensor(source), np.concatenate([target, [[np.nan, 0, 0]]]))
        assert torch.all(out.source.points.norm(dim=1) <= 6.0 + 1e-9)
        with pytest.raises(ValueError, match="empty"):
            model.encode(np.full((3, 3), 50.0))


def test_paper_configuration_builds_and_runs():
    cfg = ModelConfig.kitti_paper()
    assert (cfg.num_levels, cfg.conv_radius, cfg.first_dim, cfg.final_dim, cfg.voxel_size) == (4, 4.25, 128, 32, 0.3)
    model = PredatorModel(cfg)
    assert 20e6 < model.num_parameters() < 30e6
    source, target = scan_pair(seed=4, max_range=7.0)[:2]
    with torch.inference_mode():
        out = model(source, target)
    assert out.source.descriptors.shape[1] == 32 and torch.isfinite(out.target.overlap).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu(model, clouds, output):
    gpu = PredatorModel(model.cfg)
    gpu.load_state_dict(model.state_dict())
    gpu = gpu.to("cuda")
    with torch.inference_mode():
        out = gpu(*clouds)
    assert out.source.descriptors.is_cuda
    for side in ("source", "target"):
        for name in FIELDS:
            assert torch.allclose(
                getattr(getattr(out, side), name).cpu(), getattr(getattr(output, side), name), atol=1e-3
            )
