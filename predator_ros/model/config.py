"""Typed configuration of the PREDATOR network, its losses and its optimiser, loadable from YAML.

Two first-class presets: `ModelConfig.kitti_paper()` (the paper's odometryKITTI network and
hyper-parameters, appendix tables) and `ModelConfig.cpu_lean()` (same structure, narrower, chosen by
measurement on a 2-core CPU; see docs/MODEL.md). Lengths are in metres unless named in voxels.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml


@dataclass
class LossConfig:
    """Sec. 3.5 and the hyper-parameter table (odometryKITTI row)."""

    positive_radius: float = 0.21  # r_p: correspondences for the circle loss
    safe_radius: float = 0.75  # r_s: negatives lie farther than this
    overlap_radius: float = 0.45  # r_o: overlap label threshold
    matchability_radius: float = 0.3  # r_m: a feature-space nearest neighbour this close is correct
    num_samples: int = 512  # n_p: correspondences sampled for the circle loss
    gamma: float = 48.0  # circle-loss scale
    positive_margin: float = 0.1  # Delta_p
    negative_margin: float = 1.4  # Delta_n
    matchability_samples: int = 2048  # points per cloud for the matchability loss; 0 = all points
    matchability_switch: float = 0.3  # add the matchability loss once this fraction matches
    circle_weight: float = 1.0
    overlap_weight: float = 1.0
    matchability_weight: float = 1.0


@dataclass
class OptimConfig:
    """Appendix "Implementation and training" (odometryKITTI): SGD, batch size 1 pair."""

    learning_rate: float = 0.05
    momentum: float = 0.98
    weight_decay: float = 1e-6
    lr_decay_per_epoch: float = 0.95
    epochs: int = 150


@dataclass
class ModelConfig:
    """Network geometry and widths. Index l of the per-level lists is encoder level l."""

    voxel_size: float = 0.3  # V
    max_range: float | None = 60.0  # crop input points beyond this distance from the origin
    num_levels: int = 4  # encoder levels = strided convolutions + 1
    conv_radius: float = 4.25  # neighbourhood radius at level 0, in voxels (doubles per level)
    kernel_extent: float = 2.0  # KPConv influence distance sigma at level 0, in voxels
    kernel_shell: float = 0.66  # radius of the 14 outer kernel points, fraction of the conv radius
    first_dim: int = 32  # output of the first (simple) convolution
    level_dims: list[int] = field(default_factory=lambda: [64, 128, 256, 512])
    blocks_per_level: list[int] = field(default_factory=lambda: [1, 1, 1, 1])  # ResNet blocks
    neighbor_limits: list[int] = field(default_factory=lambda: [44, 50, 53, 55])
    neighbor_quantile: float = 0.6  # quantile used by calibrate_neighbor_limits
    leaky_slope: float = 0.1
    gnn_dim: int = 128  # b: overlap-attention width
    gnn_k: int = 10  # k-NN graph of the superpoints
    num_heads: int = 4
    decoder_dims: list[int] = field(default_factory=lambda: [128, 64])  # unary after upsamples
    final_dim: int = 32  # descriptor size
    initial_temperature: float = 0.1  # soft-assignment temperature t of Eq. 7 (learnable)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)

    def __post_init__(self) -> None:
        positive = ("voxel_size", "conv_radius", "kernel_extent", "kernel_shell", "initial_temperature")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_range is not None and not self.max_range > 0:
            raise ValueError(f"max_range must be > 0 m or None (no crop), got {self.max_range}")
        if not 0 < self.neighbor_quantile <= 1 or self.gnn_k < 1:
            raise ValueError("need 0 < neighbor_quantile <= 1 and gnn_k >= 1")
        for name in ("level_dims", "blocks_per_level", "neighbor_limits"):
            if len(getattr(self, name)) != self.num_levels:
                raise ValueError(f"{name} needs {self.num_levels} entries, got {getattr(self, name)}")
        if len(self.decoder_dims) != self.num_levels - 2:
            raise ValueError(f"decoder_dims needs {self.num_levels - 2} entries, got {self.decoder_dims}")
        if self.gnn_dim % self.num_heads:
            raise ValueError(f"gnn_dim {self.gnn_dim} is not divisible by num_heads {self.num_heads}")
        if self.num_levels < 2 or min(self.level_dims) < 4 or min(self.neighbor_limits) < 1:
            raise ValueError("need >= 2 levels, level dims >= 4 and neighbour limits >= 1")
        if min(self.blocks_per_level) < 1:
            raise ValueError(f"every level needs >= 1 ResNet block, got {self.blocks_per_level}")

    @classmethod
    def cpu_lean(cls) -> "ModelConfig":
        """The CPU default: paper structure, a quarter of the width, one ResNet block per level."""
        return cls()

    @classmethod
    def kitti_paper(cls) -> "ModelConfig":
        """The paper's odometryKITTI network: 3 strided convs, radius 4.25 V, first conv 128, final 32."""
        return cls(first_dim=128, level_dims=[256, 512, 1024, 2048], blocks_per_level=[1, 2, 2, 2],
                   neighbor_limits=[62, 64, 66, 66], neighbor_quantile=0.85, gnn_dim=256,
                   decoder_dims=[1024, 512])

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "ModelConfig":
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown model config keys: {sorted(unknown)}")
        loss = LossConfig(**data.pop("loss", {}))
        optim = OptimConfig(**data.pop("optim", {}))
        return cls(**data, loss=loss, optim=optim)

    def to_yaml(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    @classmethod
    def from_yaml(cls, path: str | Path) -> "ModelConfig":
        return cls.from_dict(yaml.safe_load(Path(path).read_text()) or {})
