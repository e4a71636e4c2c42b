"""Calibrate the neighbour limits once on training clouds; they are then frozen into the config.

A limit truncates each neighbour list to the nearest points, so it bounds the cost of every KPConv
in dense regions (near the sensor) while sparse regions keep all their neighbours. The limits
change the outputs, which is why a checkpoint stores them with the weights.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from predator_ros.geometry.pyramid import neighbor_counts
from predator_ros.model.config import ModelConfig


def calibrate_neighbor_limits(clouds_xyz: Iterable, cfg: ModelConfig, quantile: float | None = None) -> list[int]:
    """Per-level quantile (cfg.neighbor_quantile by default) of the untruncated neighbour counts.

    Assign the result with `with_neighbor_limits(cfg, limits)` before building the model.
    """
    quantile = cfg.neighbor_quantile if quantile is None else quantile
    counts = [[] for _ in range(cfg.num_levels)]
    for xyz in clouds_xyz:
        for level, level_counts in enumerate(
            neighbor_counts(xyz, cfg.voxel_size, cfg.num_levels, cfg.conv_radius, cfg.max_range)
        ):
            counts[level].append(level_counts)
    if not counts[0]:
        raise ValueError("calibrate_neighbor_limits needs at least one cloud")
    return [max(1, int(np.ceil(np.quantile(np.concatenate(c), quantile)))) for c in counts]


def with_neighbor_limits(cfg: ModelConfig, limits) -> ModelConfig:
    """A copy of cfg with the given neighbour limits frozen in."""
    return cfg.replace(neighbor_limits=[int(v) for v in limits])
