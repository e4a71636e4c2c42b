"""Augmentation for ground-vehicle scan pairs, keeping T_target_source consistent.

Each cloud gets its own rotation about its sensor origin (any yaw, small roll/pitch: the vehicle
stays upright); both get the same scale (a per-cloud scale would break correspondences); jitter
moves points independently (no change of T). If the source is rotated by R_s and the target by R_t,
a source point p that lies at T p in the target frame lies at R_t T p = (R_t T R_s^-1)(R_s p).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from predator_ros.config import ConfigModel
from predator_ros.geometry.transforms import invert, random_yaw_transform


class AugmentConfig(ConfigModel):
    enabled: bool = Field(True, description="Augment training pairs")
    max_yaw_deg: float = Field(180.0, ge=0.0, le=180.0, description="Per cloud, uniform in [-max, max] (deg)")
    relative_yaw_deg: float | None = Field(
        None,
        ge=0.0,
        le=360.0,
        description=(
            "None: each cloud its own yaw. A number: both share one yaw in [-max_yaw, max_yaw] and each adds its own in "
            "[-relative/2, relative/2], so a pair keeps the relative yaw it was recorded with, within +-relative (deg)"
        ),
    )
    max_tilt_deg: float = Field(3.0, ge=0.0, le=90.0, description="Roll and pitch, per cloud (deg)")
    jitter_sigma: float = Field(0.015, ge=0.0, description="Gaussian per coordinate, clipped at 3 sigma (m)")
    scale_min: float = Field(0.95, gt=0.0, description="One scale for both clouds, uniform in [min, max]")
    scale_max: float = Field(1.05, gt=0.0, description="See scale_min")
    max_points: int = Field(
        0, ge=0, description=("Random subsample of each cloud to at most this many points; 0 = keep all")
    )


def augment_pair(
    source: np.ndarray, target: np.ndarray, T_target_source: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(source', target', T') with T' mapping source' into the frame of target'."""
    T = np.asarray(T_target_source, dtype=np.float64)
    if not cfg.enabled:
        return source, target, T
    source, target = subsample(source, cfg.max_points, rng), subsample(target, cfg.max_points, rng)
    yaw, tilt = np.radians(cfg.max_yaw_deg), np.radians(cfg.max_tilt_deg)
    if cfg.relative_yaw_deg is None:
        R_s = random_yaw_transform(rng, yaw, tilt)
        R_t = random_yaw_transform(rng, yaw, tilt)
    else:
        shared = random_yaw_transform(rng, yaw)
        half = np.radians(cfg.relative_yaw_deg) / 2
        R_s = shared @ random_yaw_transform(rng, half, tilt)
        R_t = shared @ random_yaw_transform(rng, half, tilt)
    scale = rng.uniform(cfg.scale_min, cfg.scale_max)
    T_new = R_t @ T @ invert(R_s)
    T_new[:3, 3] *= scale
    return (
        jitter(scale * source @ R_s[:3, :3].T, cfg.jitter_sigma, rng),
        jitter(scale * target @ R_t[:3, :3].T, cfg.jitter_sigma, rng),
        T_new,
    )


def subsample(points: np.ndarray, max_points: int, rng: np.random.Generator) -> np.ndarray:
    if max_points <= 0 or len(points) <= max_points:
        return points
    return points[np.sort(rng.choice(len(points), max_points, replace=False))]


def jitter(points: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    if sigma <= 0:
        return points.astype(np.float32)
    noise = np.clip(rng.normal(0.0, sigma, points.shape), -3 * sigma, 3 * sigma)
    return (points + noise).astype(np.float32)
