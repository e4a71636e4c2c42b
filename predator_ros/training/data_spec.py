"""The train/val/test split of generated sequences and the pair-mining settings, from YAML.

Every sequence has its own seed (disjoint worlds and drives); the spec file documents which layout
styles and LiDARs each split sees, so held-out claims can be checked against it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal, Self

from pydantic import Field, field_validator, model_validator

from predator_ros.config import ConfigModel

SPLITS = ("train", "val", "test")


class SequenceSpec(ConfigModel):
    sequence: str = Field(description='KITTI sequence name under <root>/sequences/ (quote it in YAML: "00")')
    seed: int = Field(description="Seed of the world and the drive; unique across all splits")
    style: str = Field("grid", description="Layout style (predator_ros.data.synthetic.STYLES)")
    beams: int = Field(64, ge=1, description="LiDAR preset by beam count (64, 32, 16, 128, 40) when `lidar` is unset")
    lidar: str | None = Field(
        None, description="LiDAR preset by name (predator_ros.data.synthetic.LIDAR_PRESETS); None: the one of `beams`"
    )
    sensor_height: float | None = Field(
        None, gt=0.3, le=5.0, description="LiDAR height above the ground (m); None: the preset's (1.73)"
    )
    range_noise: float | None = Field(None, ge=0.0, le=0.5, description="Range noise, 1 sigma (m); None: the preset's")
    motion_distortion: bool = Field(
        False, description="Sweep each scan over the 0.1 s scan period while the car moves (not deskewed)"
    )
    dynamic_objects: int = Field(0, ge=0, le=500, description="Moving cars and pedestrians in the world; 0: none")
    clutter_scale: float = Field(
        1.0, ge=0.0, le=5.0, description="Street furniture, trees and parked cars relative to the style's (1 = as is)"
    )
    scans: int = Field(500, ge=1, description="Scans in the sequence")
    revisits: int = Field(3, ge=0, description="Guaranteed revisit events (loop pairs)")
    scan_spacing: float = Field(1.0, gt=0.0, description="Distance driven between scans (m)")
    # YAML writes the pair as a list
    cells: tuple[int, int] | None = Field(
        None, strict=False, description=("Override the style's road-grid size (small worlds for tests)")
    )

    @field_validator("lidar", "beams")
    @classmethod
    def _known_lidar(cls, value: str | int | None) -> str | int | None:
        from predator_ros.data.synthetic import lidar_preset

        if value is not None:
            lidar_preset(value)  # raises "unknown LiDAR ...; choose one of ..."
        return value

    @model_validator(mode="after")
    def _lidar_matches_beams(self) -> Self:
        beams = self.lidar_config().beams
        if self.lidar is not None and "beams" in self.model_fields_set and self.beams != beams:
            raise ValueError(f"lidar {self.lidar!r} has {beams} beams, not {self.beams}: give lidar or beams")
        return self

    def lidar_config(self):
        """The LiDAR preset with this sequence's mounting height and range noise."""
        from predator_ros.data.synthetic import lidar_preset

        return lidar_preset(self.lidar or self.beams, self.sensor_height, self.range_noise)

    def style_config(self):
        from predator_ros.data.synthetic import STYLES

        if self.style not in STYLES:
            raise ValueError(f"unknown style {self.style!r}; choose from {sorted(STYLES)}")
        style = STYLES[self.style]
        return style if self.cells is None else dataclasses.replace(style, cells=self.cells)

    def generator_settings(self) -> dict:
        """The options as the sequence's synthetic.yaml records them."""
        from predator_ros.data.synthetic.sequence import generator_settings

        return generator_settings(self.lidar_config(), self.motion_distortion, self.dynamic_objects, self.clutter_scale)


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


def pairs_path(root: str | Path, sequence: str, origin: str = "mined") -> Path:
    """A sequence's pair list of that origin (training.config.PAIR_ORIGINS): mined or along the drive."""
    return Path(root) / "pairs" / (f"{sequence}.csv" if origin == "mined" else f"{sequence}_{origin}.csv")
