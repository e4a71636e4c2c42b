"""Validation on a fixed pair subset: losses, inlier ratio, feature-match recall, registration recall,
and the overlap head's quality (AUC, how its pair mean tracks the true overlap, the paper's filter check).

Registration runs the product path with the current weights: PredatorRegistration with the shipped
RegistrationConfig defaults (sampling, correspondence filter, robust estimator), so model selection
uses the back end that ships (issue 11: another back end picked another checkpoint); without ICP
refinement, so recall reflects the learned features alone. The subset is not augmented: it is the
pairs as a vehicle sees them (loops include opposite directions).
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm

from predator_ros.geometry.metrics import (
    KITTI_MAX_RRE_DEG,
    KITTI_MAX_RTE_M,
    feature_match_recall,
    inlier_ratio,
    overlap_score_quality,
    relative_rotation_error_deg,
    relative_translation_error,
)
from predator_ros.model import PredatorLoss, PredatorModel
from predator_ros.registration import PredatorRegistration, RegistrationConfig
from predator_ros.training.dataset import PairDataset


def validate(
    model: PredatorModel, dataset: PairDataset, indices: list[int], matchability_enabled: bool, progress: bool = True
) -> dict:
    """Mean metrics over the subset (also per overlap bucket: recall_<bucket>)."""
    registrar = PredatorRegistration(model=model, config=RegistrationConfig(refinement="none", seed=0))
    loss_fn = PredatorLoss(model.cfg.loss, matchability_enabled=matchability_enabled, seed=0)
    rows = []
    try:
        for index in tqdm(indices, desc="validation", unit="pair", mininterval=30, disable=None if progress else True):
            sample = dataset.sample(index)
            with torch.inference_mode():
                enc_s, enc_t = model.encode(sample.source), model.encode(sample.target)
                output = model.match(enc_s, enc_t)
                losses = loss_fn(output, sample.T_target_source)
            result = registrar.register_encoded(enc_s.compact(), enc_t.compact())
            T = sample.T_target_source
            corr = result.correspondences
            rte = relative_translation_error(result.T_target_source[:3, 3], T[:3, 3])
            rre = relative_rotation_error_deg(result.T_target_source, T)
            quality = overlap_score_quality(
                *(side.points.cpu().numpy() for side in (output.source, output.target)),
                T,
                *(side.overlap.cpu().numpy() for side in (output.source, output.target)),
                model.cfg.loss.overlap_radius,
            )
            rows.append(
                {
                    "bucket": sample.ref.pair.bucket,
                    "loss": float(losses["total"]),
                    "circle": float(losses["circle"]),
                    "overlap": float(losses["overlap"]),
                    "matchability": float(losses["matchability"]),
                    "matched": losses["matched_fraction"],
                    "inlier_ratio": inlier_ratio(result.source_points[corr[:, 0]], result.target_points[corr[:, 1]], T),
                    "success": float(rte < KITTI_MAX_RTE_M and rre < KITTI_MAX_RRE_DEG),
                    "overlap_quality": quality,
                }
            )
    finally:
        model.train()  # PredatorRegistration put the shared model in eval mode
    return summarize(rows)


def summarize(rows: list[dict]) -> dict:
    metrics = {
        key: float(np.mean([r[key] for r in rows]))
        for key in ("loss", "circle", "overlap", "matchability", "matched", "inlier_ratio")
    }
    metrics["feature_match_recall"] = feature_match_recall([r["inlier_ratio"] for r in rows])
    metrics["registration_recall"] = float(np.mean([r["success"] for r in rows]))
    for bucket in ("10-30", "30-60", ">60"):
        members = [r["success"] for r in rows if r["bucket"] == bucket]
        metrics[f"recall_{bucket}"] = float(np.mean(members)) if members else float("nan")
    metrics.update(overlap_head_summary([r["overlap_quality"] for r in rows]))
    metrics["pairs"] = len(rows)
    return metrics


def overlap_head_summary(qualities: list) -> dict:
    """overlap_auc: mean per-pair AUC; overlap_correlation: Pearson r of each cloud's mean score with its
    true overlap; overlap_lift: share of the pairs below 30 % overlap that the 0.5 filter lifts above it."""
    means = np.concatenate([q.mean_scores for q in qualities])
    truths = np.concatenate([q.true_overlaps for q in qualities])
    low = [q for q in qualities if q.true_overlaps[0] < 0.3]
    constant = np.ptp(means) == 0 or np.ptp(truths) == 0
    return {
        "overlap_auc": float(np.nanmean([q.auc for q in qualities])),
        "overlap_correlation": float("nan") if constant else float(np.corrcoef(means, truths)[0, 1]),
        "overlap_lift": float(np.mean([q.filtered_overlap > 0.3 for q in low])) if low else float("nan"),
    }
