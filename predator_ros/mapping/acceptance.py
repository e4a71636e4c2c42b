"""Loop acceptance: several independent signals, never one fitness number.

A wrong low-overlap registration can score a good fitness on a repetitive scene, so a loop is
accepted only when all of these agree: both clouds are predicted to overlap (PREDATOR's overlap
head, when the verifier provides it), RANSAC found enough inliers and a sane inlier ratio, the
refinement fits, and the transform is consistent with odometry. Odometry drifts, so the allowed
deviation grows with the path length between the two keyframes times a drift rate, within a
floor (sensor noise on short paths) and a cap (beyond it odometry says little).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.mapping.config import AcceptanceConfig


class LoopDecision(NamedTuple):
    accepted: bool
    reason: str  # human-readable, e.g. "rejected: inlier_ratio 0.03 < 0.05"
    signals: dict  # every measured value and threshold, for logs and summaries
    failed: tuple[str, ...] = ()  # names of the failed checks, e.g. ("inlier_ratio",)


def mean_overlap(scores) -> float:
    """Mean of per-point overlap scores (or a scalar mean as given); nan when not predicted."""
    if scores is None:
        return float("nan")
    scores = np.asarray(scores, dtype=float)
    return float(scores.mean()) if scores.size else float("nan")


def odometry_tolerance(path_length: float, config: AcceptanceConfig) -> tuple[float, float]:
    """Allowed (translation m, rotation deg) deviation from odometry after `path_length` metres."""
    translation = np.clip(config.translation_drift * path_length, config.min_translation_tolerance,
                          config.max_translation_tolerance)
    rotation = np.clip(config.rotation_drift_deg * path_length, config.min_rotation_tolerance_deg,
                       config.max_rotation_tolerance_deg)
    return float(translation), float(rotation)


def decide(result, T_predicted: np.ndarray, path_length: float, config: AcceptanceConfig) -> LoopDecision:
    """Judge a verifier result against every check; `T_predicted` is odometry's T_target_source.

    `result` has T_target_source, source_overlap, target_overlap (per-point arrays, scalars or None),
    num_inliers, inlier_ratio, fitness and rmse (as predator_ros.registration.RegistrationResult).
    """
    T = np.asarray(result.T_target_source, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return LoopDecision(False, "rejected: transform is not a finite 4x4 matrix", {}, ("transform",))
    deviation = invert(T_predicted) @ T
    allowed_translation, allowed_rotation = odometry_tolerance(path_length, config)
    signals = {
        "source_overlap": mean_overlap(result.source_overlap),
        "target_overlap": mean_overlap(result.target_overlap),
        "num_inliers": int(result.num_inliers),
        "inlier_ratio": float(result.inlier_ratio),
        "fitness": float(result.fitness),
        "rmse": float(result.rmse),
        "path_length": float(path_length),
        "translation_deviation": float(np.linalg.norm(deviation[:3, 3])),
        "rotation_deviation_deg": rotation_angle_deg(deviation[:3, :3]),
        "allowed_translation": allowed_translation,
        "allowed_rotation_deg": allowed_rotation,
    }
    # (name, passed, text when failed); nan compares False, so missing overlaps must be skipped explicitly.
    s, c = signals, config
    checks = [
        ("source_overlap", np.isnan(s["source_overlap"]) or s["source_overlap"] >= c.min_overlap,
         f"source_overlap {s['source_overlap']:.2f} < {c.min_overlap:.2f}"),
        ("target_overlap", np.isnan(s["target_overlap"]) or s["target_overlap"] >= c.min_overlap,
         f"target_overlap {s['target_overlap']:.2f} < {c.min_overlap:.2f}"),
        ("num_inliers", s["num_inliers"] >= c.min_inliers, f"num_inliers {s['num_inliers']} < {c.min_inliers}"),
        ("inlier_ratio", s["inlier_ratio"] >= c.min_inlier_ratio,
         f"inlier_ratio {s['inlier_ratio']:.3f} < {c.min_inlier_ratio:.3f}"),
        ("fitness", s["fitness"] >= c.min_fitness, f"fitness {s['fitness']:.3f} < {c.min_fitness:.3f}"),
        ("rmse", s["rmse"] <= c.max_rmse, f"rmse {s['rmse']:.3f} m > {c.max_rmse:.3f} m"),
    ]
    if c.odometry_check:
        checks += [
            ("odometry_translation", s["translation_deviation"] <= allowed_translation,
             f"{s['translation_deviation']:.2f} m from odometry > {allowed_translation:.2f} m allowed "
             f"after {path_length:.0f} m"),
            ("odometry_rotation", s["rotation_deviation_deg"] <= allowed_rotation,
             f"{s['rotation_deviation_deg']:.1f} deg from odometry > {allowed_rotation:.1f} deg allowed "
             f"after {path_length:.0f} m"),
        ]
    failed = [(name, text) for name, passed, text in checks if not passed]
    if failed:
        return LoopDecision(False, "rejected: " + "; ".join(text for _, text in failed), signals,
                            tuple(name for name, _ in failed))
    return LoopDecision(True, _accepted_reason(s), signals)


def _accepted_reason(s: dict) -> str:
    overlap = "" if np.isnan(s["source_overlap"]) else \
        f"overlap {s['source_overlap']:.2f}/{s['target_overlap']:.2f}, "
    return (f"accepted: {overlap}{s['num_inliers']} inliers (ratio {s['inlier_ratio']:.2f}), "
            f"fitness {s['fitness']:.2f}, rmse {s['rmse']:.3f} m, {s['translation_deviation']:.2f} m / "
            f"{s['rotation_deviation_deg']:.1f} deg from odometry")
