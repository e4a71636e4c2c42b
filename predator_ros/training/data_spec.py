"""The train/val/test split of generated sequences and the pair-mining settings, from YAML.

Every sequence has its own seed (disjoint worlds and drives); the spec file documents which layout
styles and LiDARs each split sees, so held-out claims can be checked against it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class SequenceSpec:
    sequence: str  # KITTI sequence name under <root>/sequences/
    seed: int
    style: str = "grid"
    beams: int = 64  # 64, 32 or 16
    scans: int = 500
    revisits: int = 3  # guaranteed revisit events (loop pairs)
    scan_spacing: float = 1.0
    cells: tuple[int, int] | None = None  # override the style's road-grid size (small worlds for tests)

    def style_config(self):
        from predator_ros.data.synthetic import STYLES

        if self.style not in STYLES:
            raise ValueError(f"unknown style {self.style!r}; choose from {sorted(STYLES)}")
        style = STYLES[self.style]
        return style if self.cells is None else dataclasses.replace(style, cells=tuple(self.cells))


@dataclass(frozen=True)
class DriveSpec:
    """Extra pairs along the drive, source and target 10-40 m apart: the low-overlap regime."""

    min_distance: float = 10.0
    max_distance: float = 40.0
    every: int = 4  # one pair starts every `every` scans
    per_scan: int = 1


@dataclass
class DataSpec:
    root: str = "runs/data/synthetic_kitti"
    voxel_size: float = 0.3  # cache voxel (= model V)
    max_range: float = 60.0  # cache crop (= model range crop)
    min_overlap: float = 0.1
    train_kitti_stride: int = 2  # training: a 10 m pair every k scans (val/test: the disjoint protocol)
    refine_ground_truth: bool = False  # ICP-refine GT poses (real KITTI only; synthetic GT is exact)
    drive: DriveSpec = field(default_factory=DriveSpec)
    splits: dict[str, list[SequenceSpec]] = field(default_factory=dict)

    def __post_init__(self):
        seeds = [s.seed for split in self.splits.values() for s in split]
        names = [s.sequence for split in self.splits.values() for s in split]
        if len(set(seeds)) != len(seeds) or len(set(names)) != len(names):
            raise ValueError("every sequence needs its own seed and name across all splits")
        unknown = set(self.splits) - set(SPLITS)
        if unknown:
            raise ValueError(f"unknown splits {sorted(unknown)}; use {SPLITS}")

    def sequences(self, split: str) -> list[SequenceSpec]:
        return list(self.splits.get(split, []))

    def split_of(self, sequence: str) -> str:
        return next(name for name, seqs in self.splits.items() if any(s.sequence == sequence for s in seqs))

    @classmethod
    def from_dict(cls, data: dict) -> "DataSpec":
        data = dict(data)
        known = {f.name for f in fields(cls)}
        if set(data) - known:
            raise ValueError(f"unknown data spec keys {sorted(set(data) - known)}; known: {sorted(known)}")
        splits = {name: [SequenceSpec(**{**s, "sequence": str(s["sequence"])}) for s in seqs]
                  for name, seqs in (data.pop("splits", None) or {}).items()}
        return cls(**{**data, "drive": DriveSpec(**(data.pop("drive", None) or {})), "splits": splits})

    @classmethod
    def from_yaml(cls, path: str | Path) -> "DataSpec":
        return cls.from_dict(yaml.safe_load(Path(path).read_text()) or {})


def cache_dir(root: str | Path, sequence: str, voxel_size: float, max_range: float) -> Path:
    return Path(root) / "cache" / f"v{voxel_size:.2f}_r{max_range:g}" / sequence


def pairs_path(root: str | Path, sequence: str) -> Path:
    return Path(root) / "pairs" / f"{sequence}.csv"
