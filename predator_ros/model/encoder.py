"""The shared KPConv encoder: a simple block, ResNet bottleneck blocks and strided convolutions.

Level 0 runs a simple KPConv on the constant input feature, then ResNet blocks; every further level
starts with a strided ResNet block (from the finer level onto this level's points) followed by
ResNet blocks. The output of each level is kept: the coarsest is the bottleneck, the others are
the decoder's skip connections.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from predator_ros.geometry.pyramid import Pyramid, level_radius
from predator_ros.model.blocks import ResnetBlock, SimpleBlock
from predator_ros.model.config import ModelConfig
from predator_ros.model.kpconv import Neighborhood


def build_neighborhoods(pyramid: Pyramid, cfg: ModelConfig, kernel: np.ndarray, device):
    """(convolution neighbourhoods per level, strided neighbourhoods into levels 1..L-1,
    parent cells of levels 0..L-2 as tensors).

    The kernel (unit shell) is scaled per level; a strided convolution into level l uses the
    radius and kernel of level l-1, whose points it reads.
    """

    def hood(queries, level, support, neighbors):
        shell = cfg.kernel_shell * level_radius(cfg.voxel_size, cfg.conv_radius, level)
        sigma = cfg.kernel_extent * cfg.voxel_size * 2.0**level
        return Neighborhood(queries, support, neighbors, kernel * shell, sigma, device)

    points = pyramid.points
    convs = [hood(points[k], k, points[k], pyramid.neighbors[k]) for k in range(pyramid.num_levels)]
    strided = [hood(points[k + 1], k, points[k], pyramid.pools[k]) for k in range(pyramid.num_levels - 1)]
    parents = [torch.as_tensor(p, device=device) for p in pyramid.parents]
    return convs, strided, parents


class Encoder(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        slope, dims = cfg.leaky_slope, cfg.level_dims
        self.levels = nn.ModuleList()
        for level in range(cfg.num_levels):
            if level == 0:
                blocks, in_dim = [SimpleBlock(1, cfg.first_dim, slope)], cfg.first_dim
            else:
                blocks, in_dim = [ResnetBlock(dims[level - 1], dims[level - 1], slope, strided=True)], dims[level - 1]
            for _ in range(cfg.blocks_per_level[level]):
                blocks.append(ResnetBlock(in_dim, dims[level], slope))
                in_dim = dims[level]
            self.levels.append(nn.ModuleList(blocks))

    def forward(
        self, convs: list[Neighborhood], strided: list[Neighborhood], parents: list[torch.Tensor]
    ) -> list[torch.Tensor]:
        """Per-level output features; the input feature is a constant 1 per level-0 point."""
        x = convs[0].values.new_ones(convs[0].num_queries, 1)
        outputs = []
        for level, blocks in enumerate(self.levels):
            for index, block in enumerate(blocks):
                if level > 0 and index == 0:
                    x = block(x, strided[level - 1], parents[level - 1])
                else:
                    x = block(x, convs[level])
            outputs.append(x)
        return outputs
