"""Rigid kernel-point convolution (KPConv) as one dense and one sparse matrix product.

For a query point x with neighbours y_j (features f_j) and kernel points x_k,

    out(x) = sum_j sum_k h(y_j - x, x_k) W_k^T f_j,   h = max(0, 1 - ||y_j - x - x_k|| / sigma).

The influences h depend only on geometry: per neighbourhood (built once per cloud and shared by all
convolutions at that level) they form a sparse matrix S of shape [Nq, Ns * K] with entry
(q, j * K + k) = h. The convolution is then G = F @ [W_1 .. W_K] (dense, [Ns, K * Cout], viewed as
[Ns * K, Cout]) followed by S @ G. Each neighbour lies within sigma of only one or two kernel
points, so S holds ~10% of the dense [Nq, H, K] influences, and nothing of size [Nq, H, C] is ever
gathered.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

KERNEL_POINTS_FILE = Path(__file__).with_name("kernel_points_k15.npy")
warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")


def load_kernel_points(path: Path = KERNEL_POINTS_FILE) -> np.ndarray:
    """(15, 3) kernel: the centre, then 14 unit vectors (launchless_scripts/make_kernel_points.py)."""
    points = np.load(path)
    if points.shape != (15, 3) or not np.allclose(np.linalg.norm(points[1:], axis=1), 1.0):
        raise ValueError(f"{path} is not a centre + 14 unit-sphere kernel, shape {points.shape}")
    return points


def flat_nonzero(mask: torch.Tensor) -> torch.Tensor:
    """Flat indices of the true entries, ascending (numpy's is ~3x faster than torch's on CPU)."""
    if mask.is_cuda:
        return mask.reshape(-1).nonzero().squeeze(1)
    return torch.from_numpy(np.flatnonzero(mask.numpy()))


def csr(rows: torch.Tensor, columns: torch.Tensor, values: torch.Tensor, shape) -> torch.Tensor:
    """CSR matrix from entries already sorted by row."""
    crow = torch.zeros(shape[0] + 1, dtype=torch.int64, device=values.device)
    crow[1:] = torch.cumsum(torch.bincount(rows, minlength=shape[0]), 0)
    return torch.sparse_csr_tensor(crow.to(torch.int32), columns.to(torch.int32), values, size=shape)


class Neighborhood:
    """Kernel influences of one (query points, support points, padded neighbour list) triple."""

    def __init__(self, queries: torch.Tensor, support: torch.Tensor, neighbors: torch.Tensor,
                 kernel: torch.Tensor, sigma: float):
        num_queries, width = neighbors.shape
        num_support, num_kernel = len(support), len(kernel)
        pair = flat_nonzero(neighbors < num_support).to(queries.device)  # real (query, slot) pairs
        query, neighbor = pair // width, neighbors.reshape(-1)[pair]
        offsets = support[neighbor] - queries[query]  # [E, 3]
        offset_sq = (offsets * offsets).sum(dim=1)
        # ||o - x_k||^2 < sigma^2  <=>  2 o.x_k - |x_k|^2 > |o|^2 - sigma^2
        lifted = torch.addmm(-(kernel * kernel).sum(dim=1), offsets, 2.0 * kernel.T)  # [E, K]
        entry = flat_nonzero(lifted > (offset_sq - sigma ** 2)[:, None])
        edge, k = entry // num_kernel, entry % num_kernel
        distance = torch.sqrt(torch.clamp(offset_sq[edge] - lifted.reshape(-1)[entry], min=0.0))
        self.values = 1.0 - distance / sigma
        self.rows, self.columns = query[edge], neighbor[edge] * num_kernel + k
        self.shape = (num_queries, num_support * num_kernel)
        self.matrix = csr(self.rows, self.columns, self.values, self.shape)
        self.num_queries, self.num_support, self.num_kernel = num_queries, num_support, num_kernel
        self._transposed = None

    def transposed(self) -> torch.Tensor:
        """S^T as CSR, built on first use: only backward passes need it."""
        if self._transposed is None:
            order = torch.argsort(self.columns.to(torch.int32), stable=True)
            self._transposed = csr(self.columns[order], self.rows[order], self.values[order],
                                   self.shape[::-1])
        return self._transposed


class _SparseProduct(torch.autograd.Function):
    """S @ G with the backward S^T @ grad (torch's generic sparse backward is far slower)."""

    @staticmethod
    def forward(ctx, dense, hood):
        ctx.hood = hood
        return hood.matrix @ dense

    @staticmethod
    def backward(ctx, grad):
        return ctx.hood.transposed() @ grad.contiguous(), None


class KPConv(nn.Module):
    """Rigid KPConv with linear influence and sum aggregation (no bias: a norm always follows)."""

    def __init__(self, in_dim: int, out_dim: int, num_kernel: int = 15):
        super().__init__()
        self.in_dim, self.out_dim, self.num_kernel = in_dim, out_dim, num_kernel
        self.weight = nn.Parameter(torch.empty(in_dim, num_kernel, out_dim))
        bound = 1.0 / math.sqrt(num_kernel * in_dim)
        nn.init.uniform_(self.weight, -bound, bound)

    def forward(self, features: torch.Tensor, hood: "Neighborhood") -> torch.Tensor:
        projected = features @ self.weight.view(self.in_dim, -1)  # [Ns, K * Cout]
        return _SparseProduct.apply(projected.view(-1, self.out_dim), hood)

    def extra_repr(self) -> str:
        return f"{self.in_dim}, {self.out_dim}, kernel_points={self.num_kernel}"
