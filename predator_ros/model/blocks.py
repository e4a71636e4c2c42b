"""Building blocks of the encoder and decoder (KPConv-style, appendix "Network architecture").

Features are [N, C] tensors of one cloud (batch size 1). Every layer is followed by instance
normalisation (statistics over the points of the cloud) and a LeakyReLU, as in the appendix.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn
from torch.nn import functional as F

from predator_ros.model.kpconv import KPConv, Neighborhood


class InstanceNorm(nn.Module):
    """Normalise each channel over the points of one cloud (or over any leading dimensions)."""

    def __init__(self, dim: int, eps: float = 1e-5):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(dim))
        self.bias = nn.Parameter(torch.zeros(dim))
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        flat = x.reshape(-1, x.shape[-1])
        # Moments from two plain reductions: several times faster than var_mean over dim 0.
        mean = flat.mean(dim=0)
        var = torch.clamp((flat * flat).mean(dim=0) - mean * mean, min=0.0)
        scale = self.weight * torch.rsqrt(var + self.eps)
        return torch.addcmul(self.bias - mean * scale, x, scale)


class Unary(nn.Module):
    """Point-wise linear layer + instance norm (+ LeakyReLU)."""

    def __init__(self, in_dim: int, out_dim: int, slope: float, activate: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_dim, out_dim, bias=False)
        self.norm = InstanceNorm(out_dim)
        self.slope = slope if activate else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.norm(self.linear(x))
        return x if self.slope is None else F.leaky_relu(x, self.slope)


class SimpleBlock(nn.Module):
    """KPConv + instance norm + LeakyReLU (the first layer, on the constant input feature)."""

    def __init__(self, in_dim: int, out_dim: int, slope: float):
        super().__init__()
        self.conv = KPConv(in_dim, out_dim)
        self.norm = InstanceNorm(out_dim)
        self.slope = slope

    def forward(self, x: torch.Tensor, hood: Neighborhood) -> torch.Tensor:
        return F.leaky_relu(self.norm(self.conv(x, hood)), self.slope)


def cell_max_pool(x: torch.Tensor, parents: torch.Tensor, num_cells: int) -> torch.Tensor:
    """Channel-wise max over the finer points of each coarser grid cell (every cell has some)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="index_reduce\\(\\) is in beta")
        return x.new_zeros(num_cells, x.shape[1]).index_reduce_(0, parents, x, "amax", include_self=False)


class ResnetBlock(nn.Module):
    """ResNet bottleneck: unary C_in -> C/4, KPConv C/4 -> C/4, unary C/4 -> C, plus shortcut.

    A strided block convolves from the finer level onto the coarser level's points (its
    Neighborhood has those as queries) and max-pools the shortcut over each coarse grid cell.
    """

    def __init__(self, in_dim: int, out_dim: int, slope: float, strided: bool = False):
        super().__init__()
        mid = out_dim // 4
        self.reduce = Unary(in_dim, mid, slope)
        self.conv = SimpleBlock(mid, mid, slope)
        self.expand = Unary(mid, out_dim, slope, activate=False)
        self.shortcut = Unary(in_dim, out_dim, slope, activate=False) if in_dim != out_dim else None
        self.strided, self.slope = strided, slope

    def forward(self, x: torch.Tensor, hood: Neighborhood, parents: torch.Tensor | None = None) -> torch.Tensor:
        main = self.expand(self.conv(self.reduce(x), hood))
        skip = cell_max_pool(x, parents, hood.num_queries) if self.strided else x
        if self.shortcut is not None:
            skip = self.shortcut(skip)
        return F.leaky_relu(main + skip, self.slope)
