"""Registration metrics of the PREDATOR paper's appendix ("Evaluation metrics").

RRE/RTE and the KITTI success test (RTE < 2 m, RRE < 5 deg, the D3Feat/FCGF protocol the paper
follows), registration recall, inlier ratio (IR), feature-match recall (FMR), the overlap ratio of
Eq. 1 on already voxelised clouds, and the ECDF used to compare overlap before and after filtering
points by their predicted overlap score.

Default LiDAR thresholds: the paper uses tau1 = 10 cm for 3DMatch, i.e. 4 voxels at V = 2.5 cm.
For KITTI-scale clouds at V = 0.3 m we default to tau1 = 0.6 m (2 V): tighter than 4 V because
LiDAR range noise (a few cm) is far below the voxel size, and loose enough that two independent
voxel samplings of the same surface still count as a match. Every threshold is a parameter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import rankdata

from predator_ros.geometry.transforms import rotation_angle_deg, transform_points

KITTI_MAX_RTE_M = 2.0
KITTI_MAX_RRE_DEG = 5.0
LIDAR_INLIER_THRESHOLD_M = 0.6
FMR_INLIER_RATIO_THRESHOLD = 0.05
OVERLAP_SCORE_THRESHOLD = 0.5


def relative_rotation_error_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """RRE = arccos((trace(R_est^T R_gt) - 1) / 2) in degrees; accepts 3x3 or 4x4 matrices."""
    R_est, R_gt = np.asarray(R_est)[:3, :3], np.asarray(R_gt)[:3, :3]
    return rotation_angle_deg(R_est.T @ R_gt)


def relative_translation_error(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    """RTE = ||t_est - t_gt||_2 (metres for LiDAR)."""
    return float(np.linalg.norm(np.asarray(t_est, dtype=float) - np.asarray(t_gt, dtype=float)))


def registration_success(
    T_est: np.ndarray, T_gt: np.ndarray, max_rte: float = KITTI_MAX_RTE_M, max_rre_deg: float = KITTI_MAX_RRE_DEG
) -> bool:
    """KITTI protocol: an estimate is correct when RTE < max_rte and RRE < max_rre_deg."""
    rte = relative_translation_error(T_est[:3, 3], T_gt[:3, 3])
    rre = relative_rotation_error_deg(T_est, T_gt)
    return rte < max_rte and rre < max_rre_deg


@dataclass(frozen=True)
class RegistrationSummary:
    """Recall over all pairs; mean errors over the successful pairs only, as the paper reports them."""

    recall: float
    mean_rte: float
    mean_rre_deg: float
    num_pairs: int
    num_successful: int


def summarize_registrations(
    T_ests: Sequence[np.ndarray],
    T_gts: Sequence[np.ndarray],
    max_rte: float = KITTI_MAX_RTE_M,
    max_rre_deg: float = KITTI_MAX_RRE_DEG,
) -> RegistrationSummary:
    """Registration recall plus RTE/RRE averaged over successes (NaN when none succeeded)."""
    if len(T_ests) != len(T_gts):
        raise ValueError(f"got {len(T_ests)} estimates but {len(T_gts)} ground-truth transforms")
    rte = np.array([relative_translation_error(e[:3, 3], g[:3, 3]) for e, g in zip(T_ests, T_gts)])
    rre = np.array([relative_rotation_error_deg(e, g) for e, g in zip(T_ests, T_gts)])
    ok = (rte < max_rte) & (rre < max_rre_deg)
    n_ok = int(ok.sum())
    return RegistrationSummary(
        recall=n_ok / len(ok) if len(ok) else 0.0,
        mean_rte=float(rte[ok].mean()) if n_ok else float("nan"),
        mean_rre_deg=float(rre[ok].mean()) if n_ok else float("nan"),
        num_pairs=len(ok),
        num_successful=n_ok,
    )


def registration_recall(
    T_ests: Sequence[np.ndarray],
    T_gts: Sequence[np.ndarray],
    max_rte: float = KITTI_MAX_RTE_M,
    max_rre_deg: float = KITTI_MAX_RRE_DEG,
) -> float:
    """Fraction of pairs registered correctly under the KITTI thresholds (0 for no pairs)."""
    return summarize_registrations(T_ests, T_gts, max_rte, max_rre_deg).recall


def inlier_ratio(
    src_corr_xyz: np.ndarray, tgt_corr_xyz: np.ndarray, T_gt: np.ndarray, tau1: float = LIDAR_INLIER_THRESHOLD_M
) -> float:
    """IR: fraction of putative correspondences (p_k, q_k) with ||T_gt(p_k) - q_k|| < tau1.

    An empty correspondence set has IR 0: a matcher that found nothing cannot have found inliers.
    """
    src, tgt = np.asarray(src_corr_xyz, dtype=float), np.asarray(tgt_corr_xyz, dtype=float)
    if src.shape != tgt.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"correspondences must be two (K, 3) arrays, got {src.shape} and {tgt.shape}")
    if len(src) == 0:
        return 0.0
    residual = np.linalg.norm(transform_points(T_gt, src) - tgt, axis=1)
    return float(np.mean(residual < tau1))


def feature_match_recall(inlier_ratios: Sequence[float], tau2: float = FMR_INLIER_RATIO_THRESHOLD) -> float:
    """FMR: fraction of pairs whose inlier ratio exceeds tau2 (strictly, as IR > tau2 in the paper)."""
    ratios = np.asarray(inlier_ratios, dtype=float)
    return float(np.mean(ratios > tau2)) if len(ratios) else 0.0


def overlap_fraction(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    T_target_source: np.ndarray,
    tolerance: float,
    target_tree: cKDTree | None = None,
) -> float:
    """Eq. 1 on the given points: share of source points within `tolerance` of their target NN.

    Callers pass clouds that are already voxelised (see predator_ros.data.pairs.overlap_ratio) and
    may pass a prebuilt KD-tree of the target to reuse it across pairs.
    """
    source_xyz, target_xyz = np.asarray(source_xyz)[:, :3], np.asarray(target_xyz)[:, :3]
    if len(source_xyz) == 0 or len(target_xyz) == 0:
        return 0.0
    tree = cKDTree(target_xyz) if target_tree is None else target_tree
    distance, _ = tree.query(transform_points(T_target_source, source_xyz), distance_upper_bound=tolerance)
    return float(np.mean(distance <= tolerance))


def filtered_overlap_ratio(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    T_target_source: np.ndarray,
    source_scores: np.ndarray,
    target_scores: np.ndarray,
    tolerance: float,
    score_threshold: float = OVERLAP_SCORE_THRESHOLD,
) -> float:
    """Overlap ratio after discarding points whose predicted overlap score is below the threshold.

    This is the paper's "relative overlap ratio" experiment: a model that focuses on the overlap
    raises this number above `overlap_fraction` of the unfiltered clouds. Returns 0 when no source
    point survives the filter.
    """
    keep_src = np.asarray(source_scores) >= score_threshold
    keep_tgt = np.asarray(target_scores) >= score_threshold
    if len(keep_src) != len(source_xyz) or len(keep_tgt) != len(target_xyz):
        raise ValueError("need one overlap score per point in both clouds")
    return overlap_fraction(
        np.asarray(source_xyz)[keep_src], np.asarray(target_xyz)[keep_tgt], T_target_source, tolerance
    )


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve of scores for boolean labels (Mann-Whitney U, ties counted half);
    NaN when only one class occurs."""
    labels = np.asarray(labels, dtype=bool)
    positives = int(labels.sum())
    negatives = len(labels) - positives
    if positives == 0 or negatives == 0:
        return float("nan")
    ranks = rankdata(np.asarray(scores, dtype=float))
    return float((ranks[labels].sum() - positives * (positives + 1) / 2) / (positives * negatives))


@dataclass(frozen=True)
class OverlapScoreQuality:
    """How well predicted overlap scores of a pair mark its true overlap (labels as the overlap loss's)."""

    auc: float  # ROC AUC over the points of both clouds
    mean_scores: tuple[float, float]  # mean predicted score of the source and the target
    true_overlaps: tuple[float, float]  # share of source (target) points within the radius of the other cloud
    filtered_overlap: float  # source overlap after dropping the points of both clouds scored below 0.5


def overlap_score_quality(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    T_target_source: np.ndarray,
    source_scores: np.ndarray,
    target_scores: np.ndarray,
    radius: float,
) -> OverlapScoreQuality:
    source_in_target = transform_points(T_target_source, np.asarray(source_xyz)[:, :3])
    target_xyz = np.asarray(target_xyz)[:, :3]
    source_labels = cKDTree(target_xyz).query(source_in_target, k=1)[0] < radius
    target_labels = cKDTree(source_in_target).query(target_xyz, k=1)[0] < radius
    return OverlapScoreQuality(
        auc=roc_auc(np.concatenate([source_scores, target_scores]), np.concatenate([source_labels, target_labels])),
        mean_scores=(float(np.mean(source_scores)), float(np.mean(target_scores))),
        true_overlaps=(float(source_labels.mean()), float(target_labels.mean())),
        filtered_overlap=filtered_overlap_ratio(
            source_xyz, target_xyz, T_target_source, source_scores, target_scores, radius
        ),
    )


def relative_overlap_ecdf(values: Sequence[float], at: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """ECDF(x) = |{o_i < x}| / |O| evaluated at `at` (default: the sorted distinct values).

    Returns (x, ecdf). 1 - ecdf is the fraction of pairs with overlap >= x, the curve of the
    paper's relative-overlap figures.
    """
    values = np.sort(np.asarray(values, dtype=float))
    if len(values) == 0:
        raise ValueError("ECDF of an empty set of values is undefined")
    x = np.unique(values) if at is None else np.asarray(at, dtype=float)
    return x, np.searchsorted(values, x, side="left") / len(values)
