"""Typed configuration of the PREDATOR network and its losses, loadable from YAML.

Two first-class presets: `ModelConfig.kitti_paper()` (the paper's odometryKITTI network and
hyper-parameters, appendix tables) and `ModelConfig.cpu_lean()` (same structure, narrower, chosen by
measurement on a 2-core CPU; see docs/MODEL.md). Lengths are in metres unless named in voxels.
The optimiser is a training setting: predator_ros/training/config.py (OptimizerConfig).
"""

from __future__ import annotations

from typing import Annotated, Any, Self

from pydantic import Field, model_validator

from predator_ros.config import ConfigModel

Width = Annotated[int, Field(ge=4)]
AtLeastOne = Annotated[int, Field(ge=1)]


class LossConfig(ConfigModel):
    """Sec. 3.5 and the hyper-parameter table (odometryKITTI row)."""

    positive_radius: float = Field(0.21, gt=0.0, description="r_p: correspondences for the circle loss (m)")
    safe_radius: float = Field(0.75, gt=0.0, description="r_s: negatives lie farther than this (m)")
    overlap_radius: float = Field(0.45, gt=0.0, description="r_o: overlap label threshold (m)")
    matchability_radius: float = Field(
        0.3, gt=0.0, description=("r_m: a feature-space nearest neighbour this close is correct (m)")
    )
    num_samples: int = Field(512, ge=1, description="n_p: correspondences sampled for the circle loss")
    gamma: float = Field(48.0, gt=0.0, description="Circle-loss scale")
    positive_margin: float = Field(0.1, description="Delta_p of the circle loss")
    negative_margin: float = Field(1.4, description="Delta_n of the circle loss")
    matchability_samples: int = Field(
        2048, ge=0, description=("Points per cloud for the matchability loss; 0 = all points")
    )
    matchability_switch: float = Field(
        0.3, le=1.0, description=("Add the matchability loss once this fraction matches; < 0: from the first step")
    )
    circle_weight: float = Field(1.0, ge=0.0, description="Weight of the circle loss")
    overlap_weight: float = Field(1.0, ge=0.0, description="Weight of the overlap loss")
    matchability_weight: float = Field(1.0, ge=0.0, description="Weight of the matchability loss")


class ModelConfig(ConfigModel):
    """Network geometry and widths. Index l of the per-level lists is encoder level l."""

    voxel_size: float = Field(0.3, gt=0.0, description="V (m)")
    max_range: float | None = Field(
        60.0, gt=0.0, description=("Crop input points beyond this distance from the origin (m); None: no crop")
    )
    num_levels: int = Field(4, ge=2, description="Encoder levels = strided convolutions + 1")
    conv_radius: float = Field(
        4.25, gt=0.0, description=("Neighbourhood radius at level 0, in voxels (doubles per level)")
    )
    kernel_extent: float = Field(2.0, gt=0.0, description="KPConv influence distance sigma at level 0, in voxels")
    kernel_shell: float = Field(
        0.66, gt=0.0, description=("Radius of the 14 outer kernel points, fraction of the conv radius")
    )
    first_dim: int = Field(32, ge=1, description="Output of the first (simple) convolution")
    level_dims: list[Width] = Field([64, 128, 256, 512], description="Width of each encoder level")
    blocks_per_level: list[AtLeastOne] = Field([1, 1, 1, 1], description="ResNet blocks of each encoder level")
    neighbor_limits: list[AtLeastOne] = Field(
        [44, 50, 53, 55], description=("Neighbours kept per point at each level (calibrate_neighbor_limits)")
    )
    neighbor_quantile: float = Field(0.6, gt=0.0, le=1.0, description="Quantile used by calibrate_neighbor_limits")
    leaky_slope: float = Field(0.1, description="Negative slope of the leaky ReLUs")
    gnn_dim: int = Field(128, ge=1, description="b: overlap-attention width")
    gnn_k: int = Field(10, ge=1, description="k-NN graph of the superpoints")
    num_heads: int = Field(4, ge=1, description="Attention heads")
    decoder_dims: list[int] = Field([128, 64], description="Unary widths after the upsamples")
    final_dim: int = Field(32, ge=1, description="Descriptor size")
    initial_temperature: float = Field(0.1, gt=0.0, description=("Soft-assignment temperature t of Eq. 7 (learnable)"))
    loss: LossConfig = LossConfig()

    @model_validator(mode="before")
    @classmethod
    def _drop_legacy_optim(cls, values: Any) -> Any:
        """Checkpoints written before the optimiser moved to TrainConfig.optimizer hold an unused `optim` section."""
        return {k: v for k, v in values.items() if k != "optim"} if isinstance(values, dict) else values

    @model_validator(mode="after")
    def _levels_agree(self) -> Self:
        for name in ("level_dims", "blocks_per_level", "neighbor_limits"):
            if len(getattr(self, name)) != self.num_levels:
                raise ValueError(f"{name} needs {self.num_levels} entries, got {getattr(self, name)}")
        if len(self.decoder_dims) != self.num_levels - 2:
            raise ValueError(f"decoder_dims needs {self.num_levels - 2} entries, got {self.decoder_dims}")
        if self.gnn_dim % self.num_heads:
            raise ValueError(f"gnn_dim {self.gnn_dim} is not divisible by num_heads {self.num_heads}")
        return self

    @classmethod
    def cpu_lean(cls) -> ModelConfig:
        """The CPU default: paper structure, a quarter of the width, one ResNet block per level."""
        return cls()

    @classmethod
    def kitti_paper(cls) -> ModelConfig:
        """The paper's odometryKITTI network: 3 strided convs, radius 4.25 V, first conv 128, final 32."""
        return cls(
            first_dim=128,
            level_dims=[256, 512, 1024, 2048],
            blocks_per_level=[1, 2, 2, 2],
            neighbor_limits=[62, 64, 66, 66],
            neighbor_quantile=0.85,
            gnn_dim=256,
            decoder_dims=[1024, 512],
        )
