"""Loop acceptance: geometric evidence decides, odometry only adds a second hypothesis.

A loop closure exists to correct odometry, so a transform far from odometry must be acceptable
when the geometry supports it. Each candidate can carry two hypotheses:
  prior_free  a global registration (PREDATOR, FPFH + RANSAC) that never saw the odometry prior;
  from_prior  a local refinement (ICP) started at the loop-corrected odometry prior.
The prior-free estimate is accepted on its own evidence, with no odometry check at all: feature
correspondences that agree with it (support: count and ratio), predicted overlap on both clouds,
agreement of the overlap head with the overlap the pose actually produces, and the refinement's
fitness and RMSE. The from-prior estimate is the fallback for when the global one fails (too few
inliers at very low overlap): ICP always stays near its start, so it is trusted only where its
start is, i.e. within the drift tolerance of odometry, and only with the same overlap agreement,
which is what exposes ICP's wrong convergence on a repetitive scene when the prior is metres off.
A wrong loop that still passes is the pose graph's to reject (GNC, pose_graph.py).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.geometry.transforms import invert, rotation_angle_deg, transform_points
from predator_ros.mapping.config import AcceptanceConfig

PRIOR_FREE, FROM_PRIOR = "prior_free", "from_prior"
HORIZONTAL_NEIGHBOURS = 10  # points per local plane fit
HORIZONTAL_NORMAL_Z = 0.9  # |normal z| above this: a horizontal surface (within 26 deg of level)


@dataclass
class Hypotheses:
    """The estimates of one candidate pair: at least one of them is set."""

    prior_free: Any = None  # RegistrationResult of a global method
    from_prior: Any = None  # RegistrationResult of a local method started at the prior

    @property
    def timings(self) -> dict[str, float]:
        """Seconds per stage of both, added up."""
        total: dict[str, float] = {}
        for result in (self.prior_free, self.from_prior):
            for stage, seconds in (getattr(result, "timings", None) or {}).items():
                total[stage] = total.get(stage, 0.0) + seconds
        return total

    @classmethod
    def of(cls, verification) -> Hypotheses:
        """`verification` as Hypotheses: a single result without correspondences came from a local
        method started at the prior (ICP, GICP); one with correspondences is prior-free."""
        if isinstance(verification, cls):
            return verification
        if len(getattr(verification, "correspondences", ())) == 0:
            return cls(from_prior=verification)
        return cls(prior_free=verification)


class LoopDecision(NamedTuple):
    accepted: bool
    reason: str  # human-readable, e.g. "rejected: inlier_ratio 0.03 < 0.05"
    signals: dict  # every measured value and threshold of the reported hypothesis, for logs and summaries
    failed: tuple[str, ...] = ()  # names of the failed checks, e.g. ("inlier_ratio",)
    hypothesis: str = ""  # PRIOR_FREE or FROM_PRIOR: the one accepted (or reported, when rejected)
    result: Any = None  # its registration result, with the predicted overlap scores where there are any


def mean_overlap(scores) -> float:
    """Mean of per-point overlap scores (or a scalar mean as given); nan when not predicted."""
    if scores is None:
        return float("nan")
    scores = np.asarray(scores, dtype=float)
    return float(scores.mean()) if scores.size else float("nan")


def odometry_tolerance(path_length: float, config: AcceptanceConfig) -> tuple[float, float]:
    """Allowed (translation m, rotation deg) deviation from odometry after `path_length` metres."""
    translation = np.clip(
        config.translation_drift * path_length, config.min_translation_tolerance, config.max_translation_tolerance
    )
    rotation = np.clip(
        config.rotation_drift_deg * path_length, config.min_rotation_tolerance_deg, config.max_rotation_tolerance_deg
    )
    return float(translation), float(rotation)


def overlap_agreement(
    T_target_source: np.ndarray, reference, distance: float, structure: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[float, float]:
    """How far the overlap head agrees with the pose: per cloud, the overlap-weighted share of its structure
    points (not on horizontal surfaces) with a neighbour in the other cloud within `distance` under T.
    A global method without an overlap head weighs every point alike; nan without a global result.

    The scores are predicted before any pose exists, so a wrong pose that happens to fit some structure
    still leaves the points the network marked as overlapping without partners. Ground and other
    horizontal surfaces are left out: they find partners under any pose at the right height, which is
    how ICP on two different streets still reaches a fitness of 0.3. `structure`: structure_masks(reference),
    when the caller judges several poses of one pair."""
    if reference is None or len(reference.source_points) == 0 or len(reference.target_points) == 0:
        return float("nan"), float("nan")
    structure = structure_masks(reference) if structure is None else structure
    source = transform_points(T_target_source, reference.source_points)
    target = reference.target_points
    scores = [
        predicted
        if predicted is not None and np.ndim(predicted) == 1 and len(predicted) == len(points)
        else np.ones(len(points))
        for predicted, points in ((reference.source_overlap, source), (reference.target_overlap, target))
    ]
    agreements = []
    for points, others, weights, structural in (
        (source, target, scores[0], structure[0]),
        (target, source, scores[1], structure[1]),
    ):
        near = cKDTree(others).query(points, distance_upper_bound=distance)[0] < distance
        weights = np.asarray(weights, dtype=float) * structural
        agreements.append(float((weights * near).sum() / max(weights.sum(), 1e-12)))
    return agreements[0], agreements[1]


def structure_masks(reference) -> tuple[np.ndarray, np.ndarray]:
    """Per cloud of a prior-free result, its points not on horizontal surfaces, found in the cloud's own
    (gravity-aligned) frame: the same for every pose judged."""
    return ~horizontal(reference.source_points), ~horizontal(reference.target_points)


def horizontal(points: np.ndarray, neighbours: int = HORIZONTAL_NEIGHBOURS) -> np.ndarray:
    """Whether each point lies on a horizontal surface: the normal of its neighbourhood (smallest principal
    axis) within HORIZONTAL_NORMAL_Z of vertical. Clouds are gravity-aligned in the base frame of a car."""
    k = min(neighbours, len(points))
    if k < 3:
        return np.zeros(len(points), dtype=bool)
    _, index = cKDTree(points).query(points, k=k)
    local = points[index] - points[index].mean(axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(np.einsum("nki,nkj->nij", local, local))
    return np.abs(vectors[:, 2, 0]) > HORIZONTAL_NORMAL_Z


def correspondence_support(T_target_source: np.ndarray, reference, distance: float) -> int:
    """Feature correspondences of `reference` (a prior-free result) within `distance` under T."""
    pairs = getattr(reference, "correspondences", None)
    if pairs is None or len(pairs) == 0:
        return 0
    moved = transform_points(T_target_source, reference.source_points[pairs[:, 0]])
    return int((np.linalg.norm(moved - reference.target_points[pairs[:, 1]], axis=1) < distance).sum())


def decide(verification, T_predicted: np.ndarray, path_length: float, config: AcceptanceConfig) -> LoopDecision:
    """Judge a verification (a RegistrationResult or Hypotheses) of one pair; `T_predicted` is odometry's
    T_target_source and `path_length` the distance travelled between the two keyframes."""
    hypotheses = Hypotheses.of(verification)
    reference = hypotheses.prior_free
    structure = None if reference is None else structure_masks(reference)  # once for both hypotheses
    judged = []
    for name in (PRIOR_FREE, FROM_PRIOR):
        result = getattr(hypotheses, name)
        if result is not None:
            judged.append(judge_hypothesis(name, result, reference, T_predicted, path_length, config, structure))
    accepted = [decision for decision in judged if decision.accepted]
    if accepted:
        decision = accepted[0]  # prior-free first: its evidence does not lean on odometry
        if len(judged) == 2:
            other = judged[1] if decision is judged[0] else judged[0]
            decision.signals["other_hypothesis"] = {
                "name": other.hypothesis,
                "accepted": other.accepted,
                "reason": other.reason,
            }
        return decision
    primary = judged[0]
    reason = (
        primary.reason
        if len(judged) == 1
        else "rejected: " + "; ".join(f"{d.hypothesis}: {d.reason.removeprefix('rejected: ')}" for d in judged)
    )
    failed = tuple(dict.fromkeys(name for d in judged for name in d.failed))
    if len(judged) == 2:
        primary.signals["other_hypothesis"] = {
            "name": judged[1].hypothesis,
            "accepted": False,
            "reason": judged[1].reason,
        }
    return primary._replace(reason=reason, failed=failed)


def verify_and_decide(
    verifier,
    source,
    target,
    init_T_target_source: np.ndarray | None,
    T_predicted: np.ndarray,
    path_length: float,
    config: AcceptanceConfig,
    prior_verifier=None,
) -> tuple[Hypotheses | None, LoopDecision]:
    """Register a keyframe pair (the global estimate from `verifier`, plus ICP from the prior `init_T_target_source` when
    `prior_verifier` is given) and decide on it. A registration that fails (e.g. too few points) is a
    rejection, not an exception: one failing pair must not stop the mapping."""
    try:
        verification = Hypotheses.of(verifier(source, target, init_T_target_source))
        if prior_verifier is not None:
            verification.from_prior = prior_verifier(source, target, init_T_target_source)
        return verification, decide(verification, T_predicted, path_length, config)
    except Exception as error:
        return None, verification_failed(error)


def verification_failed(error: Exception) -> LoopDecision:
    """The rejection of a pair whose registration (or encoding) raised."""
    return LoopDecision(False, f"rejected: verification failed: {error!r}", {}, ("verification_error",))


def judge_hypothesis(
    name: str,
    result,
    reference,
    T_predicted: np.ndarray,
    path_length: float,
    config: AcceptanceConfig,
    structure: tuple[np.ndarray, np.ndarray] | None = None,
) -> LoopDecision:
    """One hypothesis against its checks; evidence from features and scores comes from `reference`, the
    prior-free result of the pair (None when there is none, e.g. ICP verifying alone); `structure` as
    overlap_agreement takes it."""
    T = np.asarray(result.T_target_source, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return LoopDecision(
            False, "rejected: transform is not a finite 4x4 matrix", {"hypothesis": name}, ("transform",), name, result
        )
    deviation = invert(T_predicted) @ T
    allowed_translation, allowed_rotation = odometry_tolerance(path_length, config)
    source_agreement, target_agreement = overlap_agreement(T, reference, config.agreement_distance, structure)
    if name == PRIOR_FREE:
        num_inliers, correspondences = int(result.num_inliers), len(result.correspondences)
    else:
        num_inliers = correspondence_support(T, reference, config.agreement_distance)
        correspondences = 0 if reference is None else len(reference.correspondences)
    signals = {
        "hypothesis": name,
        "source_overlap": mean_overlap(getattr(reference, "source_overlap", None)),
        "target_overlap": mean_overlap(getattr(reference, "target_overlap", None)),
        "num_inliers": num_inliers,
        "inlier_ratio": num_inliers / correspondences if correspondences else 0.0,
        "overlap_agreement": float(np.mean([source_agreement, target_agreement])),
        "source_agreement": source_agreement,
        "target_agreement": target_agreement,
        "fitness": float(result.fitness),
        "rmse": float(result.rmse),
        "path_length": float(path_length),
        "translation_deviation": float(np.linalg.norm(deviation[:3, 3])),
        "rotation_deviation_deg": rotation_angle_deg(deviation[:3, :3]),
        "allowed_translation": allowed_translation,
        "allowed_rotation_deg": allowed_rotation,
    }
    s = signals
    checks = evidence_checks(signals, config, name, has_reference=reference is not None)
    if name != PRIOR_FREE:  # ICP ends near where it starts: only a start within the drift tolerance makes it evidence
        checks += [
            (
                "odometry_translation",
                s["translation_deviation"] <= allowed_translation,
                f"{s['translation_deviation']:.2f} m from odometry > {allowed_translation:.2f} m allowed "
                f"after {path_length:.0f} m",
            ),
            (
                "odometry_rotation",
                s["rotation_deviation_deg"] <= allowed_rotation,
                f"{s['rotation_deviation_deg']:.1f} deg from odometry > {allowed_rotation:.1f} deg allowed "
                f"after {path_length:.0f} m",
            ),
        ]
    failed = [(check, text) for check, passed, text in checks if not passed]
    reported = (
        result
        if name == PRIOR_FREE or reference is None
        else dataclasses.replace(
            reference,
            T_target_source=T,
            fitness=result.fitness,
            rmse=result.rmse,
            num_inliers=num_inliers,
            inlier_ratio=s["inlier_ratio"],
            method=result.method,
        )
    )
    if failed:
        return LoopDecision(
            False,
            "rejected: " + "; ".join(text for _, text in failed),
            signals,
            tuple(check for check, _ in failed),
            name,
            reported,
        )
    return LoopDecision(True, _accepted_reason(s), signals, (), name, reported)


def evidence_checks(
    signals: dict, config: AcceptanceConfig, name: str, has_reference: bool = True
) -> list[tuple[str, bool, str]]:
    """(check, passed, text when failed) of a hypothesis's evidence: overlaps, agreement, inliers or prior
    support, fitness, rmse; not the odometry tolerance. `signals` as judge_hypothesis measures them (or
    as the acceptance calibration stored them); `has_reference`: a prior-free result of the pair exists."""
    # nan compares False, so missing overlaps must be skipped explicitly
    s, c = signals, config
    prior_free = name == PRIOR_FREE
    min_agreement = c.min_overlap_agreement if prior_free else c.min_prior_agreement
    checks = [
        (
            "source_overlap",
            np.isnan(s["source_overlap"]) or s["source_overlap"] >= c.min_overlap,
            f"source_overlap {s['source_overlap']:.2f} < {c.min_overlap:.2f}",
        ),
        (
            "target_overlap",
            np.isnan(s["target_overlap"]) or s["target_overlap"] >= c.min_overlap,
            f"target_overlap {s['target_overlap']:.2f} < {c.min_overlap:.2f}",
        ),
        (
            "overlap_agreement",
            np.isnan(s["overlap_agreement"]) or s["overlap_agreement"] >= min_agreement,
            f"overlap_agreement {s['overlap_agreement']:.2f} < {min_agreement:.2f}",
        ),
        ("fitness", s["fitness"] >= c.min_fitness, f"fitness {s['fitness']:.3f} < {c.min_fitness:.3f}"),
        ("rmse", s["rmse"] <= c.max_rmse, f"rmse {s['rmse']:.3f} m > {c.max_rmse:.3f} m"),
    ]
    if prior_free:
        checks[2:2] = [
            ("num_inliers", s["num_inliers"] >= c.min_inliers, f"num_inliers {s['num_inliers']} < {c.min_inliers}"),
            (
                "inlier_ratio",
                s["inlier_ratio"] >= c.min_inlier_ratio,
                f"inlier_ratio {s['inlier_ratio']:.3f} < {c.min_inlier_ratio:.3f}",
            ),
        ]
    elif has_reference:  # the features must not contradict ICP's pose
        checks.insert(
            2,
            (
                "prior_support",
                s["num_inliers"] >= c.min_prior_support,
                f"support {s['num_inliers']} < {c.min_prior_support}",
            ),
        )
    return checks


def _accepted_reason(s: dict) -> str:
    overlap = "" if np.isnan(s["source_overlap"]) else f"overlap {s['source_overlap']:.2f}/{s['target_overlap']:.2f}, "
    agreement = "" if np.isnan(s["overlap_agreement"]) else f"agreement {s['overlap_agreement']:.2f}, "
    return (
        f"accepted: {s['hypothesis']} estimate, {overlap}{agreement}{s['num_inliers']} inliers "
        f"(ratio {s['inlier_ratio']:.2f}), fitness {s['fitness']:.2f}, rmse {s['rmse']:.3f} m, "
        f"{s['translation_deviation']:.2f} m / {s['rotation_deviation_deg']:.1f} deg from odometry"
    )
