"""One call from a sequence's poses and scans to labelled KITTI-protocol and loop pairs."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np
from pydantic import Field

from predator_ros.config import ConfigModel
from predator_ros.data.pairs import BUCKETS, ScanPair, VoxelizedScans, kitti_pairs, label_pairs, loop_pairs


class PairMiningConfig(ConfigModel):
    """Pair mining parameters (metres, seconds). Defaults follow the paper's KITTI setup (V = 0.3)."""

    voxel_size: float = Field(0.3, gt=0.0, le=2.0, description="Voxel of the overlap computation (m)")
    tolerance: float | None = Field(None, gt=0.0, description="Overlap distance v (m); None = 1.5 * voxel_size")
    min_distance: float = Field(10.0, gt=0.0, description="KITTI protocol: partner at least this far (m)")
    kitti_stride: int | None = Field(
        None, ge=1, description=("None = disjoint evaluation pairs; k = a pair every k scans")
    )
    max_lookahead: int = Field(100, ge=1, description="Scans searched for the 10 m partner")
    loop_radius: float = Field(30.0, gt=0.0, description="Revisit: positions within this (m)")
    loop_min_time_gap: float = Field(30.0, ge=0.0, description="... and at least this far apart in time (s)")
    loop_min_travel: float = Field(50.0, ge=0.0, description="... and in distance driven (m)")
    loop_max_per_scan: int = Field(3, ge=1, description="Loop pairs per query scan, nearest to farthest")
    min_overlap: float | None = Field(0.1, ge=0.0, le=1.0, description="Drop pairs below; None keeps them as '<10'")
    refine: bool = Field(False, description="ICP-refine ground truth (real KITTI; synthetic GT is exact)")


def mine_pairs(
    poses: np.ndarray,
    times: np.ndarray,
    load_xyz: Callable[[int], np.ndarray],
    config: PairMiningConfig = PairMiningConfig(),
    progress: bool = True,
) -> list[ScanPair]:
    """KITTI-protocol pairs followed by loop pairs, each labelled with overlap and bucket."""
    c = config
    candidates = kitti_pairs(poses, c.min_distance, c.max_lookahead, c.kitti_stride) + loop_pairs(
        poses, times, c.loop_radius, c.loop_min_time_gap, c.loop_min_travel, c.loop_max_per_scan
    )
    scans = VoxelizedScans(load_xyz, c.voxel_size)
    return label_pairs(candidates, scans, c.min_overlap, c.refine, c.tolerance, progress)


def bucket_counts(pairs: list[ScanPair]) -> dict[str, dict[str, int]]:
    """{kind: {bucket: count}} over every bucket, zeros included, for reports and plots."""
    counts = Counter((p.kind, p.bucket) for p in pairs)
    return {kind: {b: counts[(kind, b)] for b in BUCKETS} for kind in sorted({p.kind for p in pairs})}
