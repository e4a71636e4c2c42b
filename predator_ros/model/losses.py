"""The three training losses of Sec. 3.5: circle loss, overlap loss, matchability loss.

Ground truth comes from geometry only: the voxelised points of both clouds and T_target_source.
Labels are found with KD-trees on the CPU; the losses are torch expressions on the model outputs.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn
from torch.nn import functional as F

from predator_ros.geometry.transforms import transform_points
from predator_ros.model.config import LossConfig
from predator_ros.model.predator import PairOutput

_MASKED = -1e4  # a logit that vanishes under logsumexp without producing NaN gradients


def balanced_bce(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """BCE with positives and negatives weighted inversely to their frequencies (mean of the
    two class means; just the present class's mean if only one class occurs)."""
    losses = F.binary_cross_entropy_with_logits(logits, labels.float(), reduction="none")
    means = [losses[mask].mean() for mask in (labels, ~labels) if mask.any()]
    return torch.stack(means).mean()


def circle_loss_rows(
    distance: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor, cfg: LossConfig
) -> torch.Tensor:
    """Mean over rows with >= 1 positive and >= 1 negative of

        log(1 + sum_pos exp(b_p (d - D_p)) * sum_neg exp(b_n (D_n - d))),
        b_p = gamma [d - D_p]_+,  b_n = gamma [D_n - d]_+  (weights held constant).

    Its minimum for a row, log(1 + #pos * #neg), is reached once every positive is closer than
    D_p and every negative farther than D_n.
    """
    pos_weight = cfg.gamma * torch.relu(distance - cfg.positive_margin).detach()
    neg_weight = cfg.gamma * torch.relu(cfg.negative_margin - distance).detach()
    pos_logits = (pos_weight * (distance - cfg.positive_margin)).masked_fill(~positive, _MASKED)
    neg_logits = (neg_weight * (cfg.negative_margin - distance)).masked_fill(~negative, _MASKED)
    rows = F.softplus(torch.logsumexp(pos_logits, dim=1) + torch.logsumexp(neg_logits, dim=1))
    valid = positive.any(dim=1) & negative.any(dim=1)
    return rows[valid].mean() if valid.any() else distance.sum() * 0.0


def feature_nearest(queries: torch.Tensor, candidates: torch.Tensor, chunk: int = 256) -> torch.Tensor:
    """Index of the nearest candidate descriptor (unit vectors: largest inner product) per query."""
    with torch.no_grad():  # max().indices is ~2x faster than argmax() on CPU
        return torch.cat([(q @ candidates.T).max(dim=1).indices for q in queries.split(chunk)])


class PredatorLoss(nn.Module):
    """losses = PredatorLoss(cfg)(pair_output, T_target_source) -> dict of tensors and floats.

    Keys: circle, overlap, matchability (always computed), total (matchability included only
    when `matchability_enabled`, which the trainer switches on once stats "matched_fraction"
    exceeds cfg.matchability_switch) and statistics as floats.
    """

    def __init__(self, cfg: LossConfig | None = None, matchability_enabled: bool = False, seed: int | None = None):
        super().__init__()
        self.cfg = cfg if cfg is not None else LossConfig()
        self.matchability_enabled = matchability_enabled
        self.rng = np.random.default_rng(seed)

    def forward(self, out: PairOutput, T_target_source: np.ndarray) -> dict:
        cfg, src, tgt = self.cfg, out.source, out.target
        device = src.descriptors.device
        p = transform_points(np.asarray(T_target_source, dtype=np.float64), src.points.detach().cpu().numpy())
        q = tgt.points.detach().cpu().numpy()
        tree_p, tree_q = cKDTree(p), cKDTree(q)

        def labels(distance, radius):
            return torch.as_tensor(distance < radius, device=device)

        overlap_p = labels(tree_q.query(p, k=1, workers=-1)[0], cfg.overlap_radius)
        overlap_q = labels(tree_p.query(q, k=1, workers=-1)[0], cfg.overlap_radius)
        overlap = 0.5 * (balanced_bce(src.overlap_logits, overlap_p) + balanced_bce(tgt.overlap_logits, overlap_q))

        pairs = tree_p.sparse_distance_matrix(tree_q, cfg.positive_radius, output_type="ndarray")
        circle, matched = self._circle(src.descriptors, tgt.descriptors, p, q, pairs)
        matchability = 0.5 * (
            self._matchability(src, tgt.descriptors, p, q, device)
            + self._matchability(tgt, src.descriptors, q, p, device)
        )

        total = cfg.circle_weight * circle + cfg.overlap_weight * overlap
        if self.matchability_enabled:
            total = total + cfg.matchability_weight * matchability
        correct = torch.cat([(src.overlap_logits > 0) == overlap_p, (tgt.overlap_logits > 0) == overlap_q])
        return {
            "circle": circle,
            "overlap": overlap,
            "matchability": matchability,
            "total": total,
            "matched_fraction": matched,
            "num_correspondences": int(len(pairs)),
            "overlap_ratio": float(overlap_p.float().mean()),
            "overlap_accuracy": float(correct.float().mean()),
        }

    def _circle(self, f_p, f_q, p, q, pairs):
        """Circle loss on n_p sampled correspondences, both directions; and the fraction of the
        sampled points whose feature-space nearest neighbour lies within r_m (the switch test)."""
        cfg = self.cfg
        if len(pairs) == 0:
            return f_p.sum() * 0.0, 0.0
        chosen = pairs[self.rng.choice(len(pairs), size=min(cfg.num_samples, len(pairs)), replace=False)]
        i, j = np.unique(chosen["i"]), np.unique(chosen["j"])
        geometric = np.linalg.norm(p[i][:, None, :] - q[j][None, :, :], axis=-1)
        positive = torch.as_tensor(geometric < cfg.positive_radius, device=f_p.device)
        negative = torch.as_tensor(geometric > cfg.safe_radius, device=f_p.device)
        fi, fj = f_p[torch.as_tensor(i, device=f_p.device)], f_q[torch.as_tensor(j, device=f_q.device)]
        distance = torch.sqrt(torch.clamp(2.0 - 2.0 * fi @ fj.T, min=1e-12))
        circle = 0.5 * (
            circle_loss_rows(distance, positive, negative, cfg)
            + circle_loss_rows(distance.T, positive.T, negative.T, cfg)
        )
        hits_p = self.correctly_matched(fi, f_q, p[i], q)
        hits_q = self.correctly_matched(fj, f_p, q[j], p)
        return circle, float(np.concatenate([hits_p, hits_q]).mean())

    def correctly_matched(self, queries, candidates, query_xyz, candidate_xyz) -> np.ndarray:
        """Whether each query's feature-space nearest neighbour is within r_m in space."""
        nearest = feature_nearest(queries.detach(), candidates.detach()).cpu().numpy()
        return np.linalg.norm(query_xyz - candidate_xyz[nearest], axis=1) < self.cfg.matchability_radius

    def _matchability(self, side, other_descriptors, xyz, other_xyz, device) -> torch.Tensor:
        """Matchability BCE with labels from the current descriptors, on a random point subset."""
        count = len(xyz)
        samples = self.cfg.matchability_samples
        index = np.arange(count) if samples <= 0 or samples >= count else self.rng.choice(count, samples, replace=False)
        index_t = torch.as_tensor(index, device=device)
        hits = self.correctly_matched(side.descriptors[index_t], other_descriptors, xyz[index], other_xyz)
        return balanced_bce(side.matchability_logits[index_t], torch.as_tensor(hits, device=device))
