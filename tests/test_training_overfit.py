"""The overlap and matchability heads can learn (issue 23, diagnosis): trained on one pair (fixed
points, no augmentation) from a fresh initialisation with the three PREDATOR losses, both separate
their labels almost perfectly within 150 steps. A head whose gradient path were cut, or whose labels
were wrong, stays near AUC 0.5 here."""

import numpy as np
import torch

from predator_ros.geometry.metrics import overlap_score_quality, roc_auc
from predator_ros.geometry.transforms import transform_points
from predator_ros.model import ModelConfig, PredatorLoss, PredatorModel
from predator_ros.training.data_spec import DataSpec
from predator_ros.training.dataset import PairDataset
from tests.training_helpers import make_tiny_data


def test_the_heads_overfit_one_pair(tmp_path):
    spec = make_tiny_data(tmp_path)
    dataset = PairDataset(DataSpec.from_yaml(spec), "train", tmp_path)
    sample = dataset.sample(int(np.flatnonzero(dataset.buckets() == "30-60")[0]))
    rng = np.random.default_rng(0)
    source, target = (cloud[rng.choice(len(cloud), 1500, replace=False)] for cloud in (sample.source, sample.target))
    torch.manual_seed(0)
    torch.set_num_threads(1)
    model = PredatorModel(ModelConfig.cpu_lean())
    loss = PredatorLoss(model.cfg.loss, matchability_enabled=True, seed=0)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    inputs = model.prepare(source), model.prepare(target)
    for _ in range(150):
        optimizer.zero_grad()
        loss(model.match(*(model.encode(i) for i in inputs)), sample.T_target_source)["total"].backward()
        optimizer.step()

    with torch.inference_mode():
        out = model.match(*(model.encode(i) for i in inputs))
    points = out.source.points.numpy(), out.target.points.numpy()
    quality = overlap_score_quality(
        *points, sample.T_target_source, out.source.overlap.numpy(), out.target.overlap.numpy(), 0.45
    )
    assert 0.15 < quality.true_overlaps[0] < 0.6
    assert quality.auc > 0.95, quality
    matched = loss.correctly_matched(  # the matchability labels: nearest descriptor within r_m
        out.source.descriptors, out.target.descriptors, transform_points(sample.T_target_source, points[0]), points[1]
    )
    assert 0.02 < matched.mean() < 0.98
    assert roc_auc(out.source.matchability.numpy(), matched) > 0.95
