"""The assembled PREDATOR network with a cacheable per-cloud half.

`encode` does everything that depends on one cloud only (pyramid, KPConv encoder, bottleneck
projection and the first GNN of the overlap-attention module) and returns an `Encoded` that can be
kept, e.g. once per keyframe. Its numpy half, `prepare` (pyramid and kernel influences, no autograd),
can run ahead on another thread, as the trainer does for the next step. `match` does the pair-dependent rest (cross-attention, second GNN,
overlap scores, decoder). `forward(src, tgt)` is exactly `match(encode(src), encode(tgt))`.
Use torch.inference_mode() for inference; nothing here behaves differently in eval mode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from predator_ros.geometry.pyramid import Pyramid, build_pyramid
from predator_ros.model.attention import GNN, OverlapAttention
from predator_ros.model.config import ModelConfig
from predator_ros.model.decoder import Decoder
from predator_ros.model.encoder import Encoder, build_neighborhoods
from predator_ros.model.kpconv import load_kernel_points


@dataclass
class Encoded:
    """One encoded cloud. Coordinates are float64 in the input frame; features float32."""

    points: list[torch.Tensor]  # per level (N_l, 3); level 0 = the voxelised input points
    upsamples: list[torch.Tensor]  # [l]: nearest level-(l+1) point of each level-l point
    superpoint_knn: torch.Tensor  # (N', k) k-NN graph of the superpoints, self first
    skips: list[torch.Tensor]  # encoder features of levels 0 .. L-2
    superpoint_features: torch.Tensor  # (N', b): bottleneck features after the first GNN
    pyramid: Pyramid | None = None  # neighbour and pooling indices (numpy); None once compacted

    def _map(self, fn, keep_pyramid: bool = True) -> Encoded:
        return Encoded(
            points=[fn(p) for p in self.points],
            upsamples=[fn(u) for u in self.upsamples],
            superpoint_knn=fn(self.superpoint_knn),
            skips=[fn(s) for s in self.skips],
            superpoint_features=fn(self.superpoint_features),
            pyramid=self.pyramid if keep_pyramid else None,
        )

    def detach(self) -> Encoded:
        """A copy cut from the autograd graph (what a cache should hold)."""
        return self._map(torch.Tensor.detach)

    def compact(self) -> Encoded:
        """Detached, without the pyramid's neighbour lists: all that `match` needs."""
        return self._map(torch.Tensor.detach, keep_pyramid=False)

    def to(self, device) -> Encoded:
        return self._map(lambda t: t.to(device))

    @property
    def num_points(self) -> int:
        return len(self.points[0])


@dataclass
class EncoderInputs:
    """What the encoder reads of one cloud: its pyramid and the kernel influences of every level."""

    pyramid: Pyramid
    neighborhoods: tuple  # build_neighborhoods(): (convolutions, strided convolutions, parent cells)


@dataclass
class SideOutput:
    """Per-cloud outputs of a matched pair (tensors on the model's device)."""

    points: torch.Tensor  # (N, 3) float64 voxelised input points, input frame
    descriptors: torch.Tensor  # (N, D) L2-normalised
    overlap: torch.Tensor  # (N,) in [0, 1]
    matchability: torch.Tensor  # (N,) in [0, 1]
    overlap_logits: torch.Tensor  # (N,) pre-sigmoid, for numerically stable losses
    matchability_logits: torch.Tensor  # (N,)
    coarse_points: torch.Tensor  # (N', 3) float64 superpoints, input frame
    coarse_overlap: torch.Tensor  # (N',) o of the superpoints
    coarse_cross_overlap: torch.Tensor  # (N',) o~ of the superpoints (Eq. 7)


@dataclass
class PairOutput:
    source: SideOutput
    target: SideOutput


class PredatorModel(nn.Module):
    def __init__(self, cfg: ModelConfig | None = None):
        super().__init__()
        self.cfg = cfg if cfg is not None else ModelConfig.cpu_lean()
        self.register_buffer("kernel_points", torch.as_tensor(load_kernel_points(), dtype=torch.float32))
        self.encoder = Encoder(self.cfg)
        self.bottle = nn.Linear(self.cfg.level_dims[-1], self.cfg.gnn_dim)
        self.gnn = GNN(self.cfg.gnn_dim, self.cfg.leaky_slope)
        self.attention = OverlapAttention(
            self.cfg.gnn_dim, self.cfg.num_heads, self.cfg.leaky_slope, self.cfg.initial_temperature
        )
        self.decoder = Decoder(self.cfg)

    @property
    def device(self) -> torch.device:
        return self.kernel_points.device

    def build_pyramid(self, xyz) -> Pyramid:
        """Crop, voxelise and index one raw (N, 3) cloud in metres (numpy or tensor)."""
        if isinstance(xyz, torch.Tensor):
            xyz = xyz.detach().cpu().numpy()
        cfg = self.cfg
        return build_pyramid(
            xyz, cfg.voxel_size, cfg.num_levels, cfg.conv_radius, cfg.neighbor_limits, cfg.gnn_k, cfg.max_range
        )

    def prepare(self, xyz) -> EncoderInputs:
        """The numpy half of `encode`: raw (N, 3) points (or their pyramid) -> pyramid and influences."""
        pyramid = xyz if isinstance(xyz, Pyramid) else self.build_pyramid(xyz)
        kernel = self.kernel_points.detach().cpu().numpy().astype(np.float64)
        return EncoderInputs(pyramid, build_neighborhoods(pyramid, self.cfg, kernel, self.device))

    def encode(self, xyz) -> Encoded:
        """Per-cloud half: raw (N, 3) points, a pyramid or prepared inputs -> encoder features, first-GNN features."""
        inputs = xyz if isinstance(xyz, EncoderInputs) else self.prepare(xyz)
        pyramid, device = inputs.pyramid, self.device
        levels = self.encoder(*inputs.neighborhoods)
        knn = torch.as_tensor(pyramid.superpoint_knn, device=device)
        return Encoded(
            points=[torch.as_tensor(p + pyramid.anchor, device=device) for p in pyramid.points],
            upsamples=[torch.as_tensor(u, device=device) for u in pyramid.upsamples],
            superpoint_knn=knn,
            skips=levels[:-1],
            superpoint_features=self.gnn(self.bottle(levels[-1]), knn),
            pyramid=pyramid,
        )

    def match(self, source: Encoded, target: Encoded) -> PairOutput:
        """Pair half: overlap attention and decoder for two encoded clouds."""
        coarse_p, coarse_q = self.attention(
            source.superpoint_features, source.superpoint_knn, target.superpoint_features, target.superpoint_knn
        )
        return PairOutput(self._decode(source, *coarse_p), self._decode(target, *coarse_q))

    def forward(self, xyz_source, xyz_target) -> PairOutput:
        return self.match(self.encode(xyz_source), self.encode(xyz_target))

    def _decode(self, encoded: Encoded, features, overlap, cross_overlap) -> SideOutput:
        x = torch.cat([features, overlap[:, None], cross_overlap[:, None]], dim=1)
        descriptors, overlap_logits, match_logits = self.decoder(x, encoded.skips, encoded.upsamples)
        return SideOutput(
            points=encoded.points[0],
            descriptors=descriptors,
            overlap=torch.sigmoid(overlap_logits),
            matchability=torch.sigmoid(match_logits),
            overlap_logits=overlap_logits,
            matchability_logits=match_logits,
            coarse_points=encoded.points[-1],
            coarse_overlap=overlap,
            coarse_cross_overlap=cross_overlap,
        )

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
