"""One call from a sequence's poses and scans to labelled KITTI-protocol and loop pairs."""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from predator_ros.data.pairs import BUCKETS, ScanPair, VoxelizedScans, kitti_pairs, label_pairs, loop_pairs


@dataclass(frozen=True)
class PairMiningConfig:
    """Pair mining parameters (metres, seconds). Defaults follow the paper's KITTI setup (V = 0.3)."""

    voxel_size: float = 0.3           # (0, 2]: voxel of the overlap computation
    tolerance: float | None = None    # overlap distance v; None = 1.5 * voxel_size
    min_distance: float = 10.0        # KITTI protocol: partner at least this far
    kitti_stride: int | None = None   # None = disjoint evaluation pairs; k = a pair every k scans
    max_lookahead: int = 100          # scans searched for the 10 m partner
    loop_radius: float = 30.0         # revisit: positions within this
    loop_min_time_gap: float = 30.0   # ... and at least this far apart in time
    loop_min_travel: float = 50.0     # ... and in distance driven
    loop_max_per_scan: int = 3        # loop pairs per query scan, nearest to farthest
    min_overlap: float | None = 0.1   # drop pairs below; None keeps them as '<10'
    refine: bool = False              # ICP-refine ground truth (real KITTI; synthetic GT is exact)

    def __post_init__(self):
        if not 0 < self.voxel_size <= 2:
            raise ValueError(f"voxel_size must be in (0, 2] m, got {self.voxel_size}")
        if self.min_distance <= 0 or self.loop_radius <= 0:
            raise ValueError("min_distance and loop_radius must be positive")
        if self.loop_max_per_scan < 1 or self.max_lookahead < 1:
            raise ValueError("loop_max_per_scan and max_lookahead must be at least 1")

    @classmethod
    def from_dict(cls, values: dict) -> "PairMiningConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown pair mining parameters {sorted(unknown)}; known: {sorted(known)}")
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | Path) -> "PairMiningConfig":
        import yaml

        return cls.from_dict(yaml.safe_load(Path(path).read_text()) or {})


def mine_pairs(poses: np.ndarray, times: np.ndarray, load_xyz: Callable[[int], np.ndarray],
               config: PairMiningConfig = PairMiningConfig(), progress: bool = True) -> list[ScanPair]:
    """KITTI-protocol pairs followed by loop pairs, each labelled with overlap and bucket."""
    c = config
    candidates = kitti_pairs(poses, c.min_distance, c.max_lookahead, c.kitti_stride) + loop_pairs(
        poses, times, c.loop_radius, c.loop_min_time_gap, c.loop_min_travel, c.loop_max_per_scan)
    scans = VoxelizedScans(load_xyz, c.voxel_size)
    return label_pairs(candidates, scans, c.min_overlap, c.refine, c.tolerance, progress)


def bucket_counts(pairs: list[ScanPair]) -> dict[str, dict[str, int]]:
    """{kind: {bucket: count}} over every bucket, zeros included, for reports and plots."""
    counts = Counter((p.kind, p.bucket) for p in pairs)
    return {kind: {b: counts[(kind, b)] for b in BUCKETS} for kind in sorted({p.kind for p in pairs})}
