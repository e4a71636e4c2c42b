"""KPConv: the shipped kernel, the sparse operator against the defining sum, its custom backward."""

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from predator_ros.cli import app
from predator_ros.geometry.pyramid import LevelIndex
from predator_ros.model.kpconv import KERNEL_POINTS_FILE, KPConv, Neighborhood, load_kernel_points

ROOT = Path(__file__).resolve().parents[1]
SIGMA, SHELL, RADIUS = 0.6, 0.84, 1.275


def repulsion_energy(points):
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return (1.0 / d[np.triu_indices(len(points), 1)]).sum()


def test_kernel_file_is_reproduced_by_its_command(tmp_path):
    out = tmp_path / "kernel.npy"
    result = CliRunner().invoke(app, ["make-kernel-points", "--output", str(out)])
    assert result.exit_code == 0, result.output
    # Equal up to round-off: another CPU kind rounds the last bits of the optimisation differently (2e-15 seen).
    np.testing.assert_allclose(np.load(out), np.load(KERNEL_POINTS_FILE), rtol=0, atol=1e-12)
    kernel = load_kernel_points()
    assert kernel.shape == (15, 3) and np.all(kernel[0] == 0)
    assert np.allclose(np.linalg.norm(kernel[1:], axis=1), 1.0)
    random_shells = [np.random.default_rng(s).normal(size=(14, 3)) for s in range(20)]
    random_energy = min(repulsion_energy(p / np.linalg.norm(p, axis=1, keepdims=True)) for p in random_shells)
    assert repulsion_energy(kernel[1:]) < random_energy
    with pytest.raises(ValueError):
        bad = tmp_path / "bad.npy"
        np.save(bad, kernel[:10])
        load_kernel_points(bad)


@pytest.fixture(scope="module")
def geometry():
    rng = np.random.default_rng(0)
    support = rng.uniform(0, 4, (300, 3))
    queries = support[::3] + rng.normal(0, 0.05, (100, 3))
    neighbors = LevelIndex(support, RADIUS).radius_neighbors(queries, limit=25)
    return queries, support, neighbors, load_kernel_points() * SHELL


def hood_of(geometry, neighbors=None):
    queries, support, default, kernel = geometry
    return Neighborhood(queries, support, default if neighbors is None else neighbors, kernel, SIGMA, dtype=np.float64)


def direct_kpconv(geometry, features, weight):
    """sum_j sum_k max(0, 1 - |y_j - x - x_k| / sigma) W_k^T f_j, written out."""
    queries, support, neighbors, kernel = (torch.as_tensor(a) for a in geometry)
    out = torch.zeros(len(queries), weight.shape[2], dtype=features.dtype)
    for q in range(len(queries)):
        for j in neighbors[q]:
            if j == len(support):
                continue
            h = torch.relu(1 - torch.linalg.norm(support[j] - queries[q] - kernel, dim=1) / SIGMA)
            out[q] += torch.einsum("k,c,ckd->d", h, features[j], weight)
    return out


@pytest.mark.parametrize("in_dim", [1, 4])
def test_sparse_kpconv_equals_the_direct_sum(geometry, in_dim):
    queries, support, neighbors, _ = geometry
    torch.manual_seed(0)
    conv = KPConv(in_dim, 6).double()
    features = torch.randn(len(support), in_dim, dtype=torch.float64)
    hood = hood_of(geometry)
    assert torch.all(hood.values > 0) and torch.all(hood.values <= 1)
    expected = direct_kpconv(geometry, features, conv.weight.detach())
    assert torch.allclose(conv(features, hood), expected, atol=1e-10)
    # Extra shadow columns change nothing.
    padded = np.concatenate([neighbors, np.full((len(queries), 5), len(support))], axis=1)
    assert torch.allclose(conv(features, hood_of(geometry, padded)), expected, atol=1e-10)


@pytest.mark.parametrize("in_dim", [1, 3])
def test_custom_backward_equals_autograd_of_the_direct_sum(geometry, in_dim):
    torch.manual_seed(1)
    conv = KPConv(in_dim, 5).double()
    features = torch.randn(len(geometry[1]), in_dim, dtype=torch.float64, requires_grad=True)
    probe = torch.randn(len(geometry[0]), 5, dtype=torch.float64)
    (conv(features, hood_of(geometry)) * probe).sum().backward()
    grads = features.grad.clone(), conv.weight.grad.clone()
    features.grad = None
    weight = conv.weight.detach().clone().requires_grad_()
    (direct_kpconv(geometry, features, weight) * probe).sum().backward()
    assert torch.allclose(grads[0], features.grad, atol=1e-10)
    assert torch.allclose(grads[1], weight.grad, atol=1e-10)
