"""Losses of Sec. 3.5 on constructed cases, the matchability switch, gradients to every weight."""

import numpy as np
import pytest
import torch
from registration_scene import scan_pair

from predator_ros.geometry.transforms import from_xyz_rpy, invert, transform_points
from predator_ros.model import LossConfig, ModelConfig, PairOutput, PredatorLoss, PredatorModel, SideOutput
from predator_ros.model.losses import balanced_bce, circle_loss_rows

CFG = LossConfig()
TWINS, EXTRAS = 40, 8
T_TARGET_SOURCE = from_xyz_rpy(3.0, -1.0, 0.2, 0.0, 0.0, 1.1)


def side(points, descriptors, overlap_logits, match_logits):
    zeros = torch.zeros(1)
    return SideOutput(
        points=torch.as_tensor(points),
        descriptors=descriptors,
        overlap=torch.sigmoid(overlap_logits),
        matchability=torch.sigmoid(match_logits),
        overlap_logits=overlap_logits,
        matchability_logits=match_logits,
        coarse_points=torch.zeros(1, 3, dtype=torch.float64),
        coarse_overlap=zeros,
        coarse_cross_overlap=zeros,
    )


def constructed_pair(swap=False, flip_scores=False):
    """Target: 48 points >= 1 m apart. Source: the first 40 of them in the source frame plus 8
    points outside the overlap. Descriptors: a distinct +-e_i per point (distinct ones are
    sqrt(2) > Delta_n apart), shared by the twins, or given to the wrong twin when swapped."""
    grid = np.stack(np.meshgrid(np.arange(8), np.arange(6), [0.0]), -1).reshape(-1, 3) * 1.5
    target = grid[:TWINS]
    source = np.concatenate(
        [
            transform_points(invert(T_TARGET_SOURCE), target),
            transform_points(invert(T_TARGET_SOURCE), grid[TWINS:] + [0, 0, 30.0]),
        ]
    )
    basis = torch.cat([torch.eye(32), -torch.eye(32)])
    source_desc = basis[: TWINS + EXTRAS]
    target_desc = basis[:TWINS].roll(1, dims=0) if swap else basis[:TWINS]
    sign = -1.0 if flip_scores else 1.0
    source_logits = sign * torch.cat([torch.full((TWINS,), 9.0), torch.full((EXTRAS,), -9.0)])
    target_logits = sign * torch.full((TWINS,), 9.0)
    return PairOutput(
        side(source, source_desc.requires_grad_(), source_logits, source_logits),
        side(target, target_desc.requires_grad_(), target_logits, target_logits),
    )


def test_circle_loss_reaches_its_minimum_on_separated_descriptors():
    positive = torch.eye(6, dtype=torch.bool)
    negative = ~positive
    perfect = torch.where(positive, 0.05, 1.5)
    minimum = torch.log(torch.tensor(1.0 + 1 * 5))
    assert torch.allclose(circle_loss_rows(perfect, positive, negative, CFG), minimum)
    swapped = torch.where(positive, 1.5, 0.05)
    assert circle_loss_rows(swapped, positive, negative, CFG) > 100 * minimum
    # Rows without positives (or negatives) do not count.
    positive[0, 0] = False
    assert torch.allclose(circle_loss_rows(perfect, positive, negative, CFG), minimum)


def test_balanced_bce_weights_classes_equally():
    labels = torch.tensor([True] * 9 + [False])
    logits = torch.full((10,), 5.0)
    bce = torch.nn.functional.binary_cross_entropy_with_logits
    expected = 0.5 * (bce(torch.tensor(5.0), torch.tensor(1.0)) + bce(torch.tensor(5.0), torch.tensor(0.0)))
    assert torch.allclose(balanced_bce(logits, labels), expected)
    assert torch.allclose(balanced_bce(logits[:9], labels[:9]), bce(logits[:9], torch.ones(9)))


def test_pair_loss_perfect_versus_swapped():
    loss = PredatorLoss(CFG, seed=0)
    perfect = loss(constructed_pair(), T_TARGET_SOURCE)
    assert perfect["num_correspondences"] == TWINS
    assert perfect["overlap_ratio"] == pytest.approx(TWINS / (TWINS + EXTRAS))
    assert perfect["circle"].item() == pytest.approx(np.log(1 + (TWINS - 1)), rel=1e-5)
    assert perfect["matched_fraction"] == 1.0 and perfect["overlap_accuracy"] == 1.0
    assert perfect["overlap"].item() < 1e-3 and perfect["matchability"].item() < 1e-3
    swapped = loss(constructed_pair(swap=True, flip_scores=True), T_TARGET_SOURCE)
    assert swapped["matched_fraction"] == 0.0 and swapped["overlap_accuracy"] == 0.0
    assert swapped["circle"] > 10 * perfect["circle"] and swapped["overlap"] > 5.0
    # Swapped descriptors match nothing, so the twins' high matchability logits are now wrong.
    assert loss(constructed_pair(swap=True), T_TARGET_SOURCE)["matchability"] > 5.0
    assert torch.allclose(perfect["total"], perfect["circle"] + perfect["overlap"])


def test_matchability_switch_and_weights():
    pair = constructed_pair(swap=True)
    off = PredatorLoss(CFG, seed=0)(pair, T_TARGET_SOURCE)
    on = PredatorLoss(CFG.replace(matchability_weight=2.0), matchability_enabled=True, seed=0)(pair, T_TARGET_SOURCE)
    assert torch.allclose(off["total"], off["circle"] + off["overlap"])
    assert torch.allclose(on["total"], on["circle"] + on["overlap"] + 2.0 * on["matchability"])


def test_no_overlap_gives_finite_zero_circle_loss():
    pair = constructed_pair()
    far = from_xyz_rpy(500.0, 0, 0, 0, 0, 0) @ T_TARGET_SOURCE
    losses = PredatorLoss(CFG, seed=0)(pair, far)
    assert losses["num_correspondences"] == 0 and losses["circle"].item() == 0.0
    assert losses["matched_fraction"] == 0.0 and torch.isfinite(losses["total"])
    losses["total"].backward()


def test_gradients_reach_every_parameter():
    torch.manual_seed(0)
    model = PredatorModel(ModelConfig.cpu_lean())
    source, target, T = scan_pair(seed=5, offset=(2.0, 1.0), max_range=9.0)
    losses = PredatorLoss(model.cfg.loss, matchability_enabled=True, seed=0)(model(source, target), T)
    assert losses["num_correspondences"] > 100 and all(torch.isfinite(losses[k]) for k in ("circle", "overlap"))
    losses["total"].backward()
    dead = [name for name, p in model.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert dead == []
