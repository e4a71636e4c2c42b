"""The train/val/test split of generated sequences and the pair-mining settings, from YAML.

Every sequence has its own seed (disjoint worlds and drives); the spec file documents which layout
styles and LiDARs each split sees, so held-out claims can be checked against it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal, Self

from pydantic import Field, model_validator

from predator_ros.config import ConfigModel

SPLITS = ("train", "val", "test")


class SequenceSpec(ConfigModel):
    sequence: str = Field(description='KITTI sequence name under <root>/sequences/ (quote it in YAML: "00")')
    seed: int = Field(description="Seed of the world and the drive; unique across all splits")
    style: str = Field("grid", description="Layout style (predator_ros.data.synthetic.STYLES)")
    beams: int = Field(64, ge=1, description="LiDAR beams: 64, 32 or 16")
    scans: int = Field(500, ge=1, description="Scans in the sequence")
    revisits: int = Field(3, ge=0, description="Guaranteed revisit events (loop pairs)")
    scan_spacing: float = Field(1.0, gt=0.0, description="Distance driven between scans (m)")
    # YAML writes the pair as a list
    cells: tuple[int, int] | None = Field(
        None, strict=False, description=("Override the style's road-grid size (small worlds for tests)")
    )

    def style_config(self):
        from predator_ros.data.synthetic import STYLES

        if self.style not in STYLES:
            raise ValueError(f"unknown style {self.style!r}; choose from {sorted(STYLES)}")
        style = STYLES[self.style]
        return style if self.cells is None else dataclasses.replace(style, cells=self.cells)


class DriveSpec(ConfigModel):
    """Extra pairs along the drive, source and target 10-40 m apart: the low-overlap regime."""

    min_distance: float = Field(10.0, ge=0.0, description="Source and target at least this far apart (m)")
    max_distance: float = Field(40.0, ge=0.0, description="... and at most this far (m)")
    every: int = Field(4, ge=1, description="One pair starts every `every` scans")
    per_scan: int = Field(1, ge=0, description="Pairs per starting scan")


class DataSpec(ConfigModel):
    root: str = Field("runs/data/synthetic_kitti", description="Where the sequences, caches and pairs go")
    voxel_size: float = Field(0.3, gt=0.0, description="Cache voxel (m), = model V")
    max_range: float = Field(60.0, gt=0.0, description="Cache crop (m), = model range crop")
    min_overlap: float = Field(0.1, ge=0.0, le=1.0, description="Pairs below this overlap are dropped")
    train_kitti_stride: int = Field(
        2, ge=1, description=("Training: a 10 m pair every k scans (val/test: the disjoint protocol)")
    )
    refine_ground_truth: bool = Field(False, description="ICP-refine GT poses (real KITTI only; synthetic GT is exact)")
    drive: DriveSpec = DriveSpec()
    splits: dict[Literal[SPLITS], list[SequenceSpec]] = Field({}, description="Sequences of each split")

    @model_validator(mode="after")
    def _unique_sequences(self) -> Self:
        seeds = [s.seed for split in self.splits.values() for s in split]
        names = [s.sequence for split in self.splits.values() for s in split]
        if len(set(seeds)) != len(seeds) or len(set(names)) != len(names):
            raise ValueError("every sequence needs its own seed and name across all splits")
        return self

    def sequences(self, split: str) -> list[SequenceSpec]:
        return list(self.splits.get(split, []))

    def split_of(self, sequence: str) -> str:
        return next(name for name, seqs in self.splits.items() if any(s.sequence == sequence for s in seqs))


def cache_dir(root: str | Path, sequence: str, voxel_size: float, max_range: float) -> Path:
    return Path(root) / "cache" / f"v{voxel_size:.2f}_r{max_range:g}" / sequence


def pairs_path(root: str | Path, sequence: str) -> Path:
    return Path(root) / "pairs" / f"{sequence}.csv"
