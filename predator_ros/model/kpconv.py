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
import scipy.sparse
import torch
from torch import nn

KERNEL_POINTS_FILE = Path(__file__).with_name("kernel_points_k15.npy")


def load_kernel_points(path: Path = KERNEL_POINTS_FILE) -> np.ndarray:
    """(15, 3) kernel: the centre, then 14 unit vectors (launchless_scripts/make_kernel_points.py)."""
    points = np.load(path)
    if points.shape != (15, 3) or not np.allclose(np.linalg.norm(points[1:], axis=1), 1.0):
        raise ValueError(f"{path} is not a centre + 14 unit-sphere kernel, shape {points.shape}")
    return points


def csr(crow: np.ndarray, columns: np.ndarray, values: np.ndarray, shape, device) -> torch.Tensor:
    """torch CSR tensor on `device` from numpy parts (int32 indices)."""
    parts = [
        torch.from_numpy(np.ascontiguousarray(a)).to(device)
        for a in (crow.astype(np.int32), columns.astype(np.int32), values)
    ]
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
        return torch.sparse_csr_tensor(*parts, size=shape, check_invariants=False)


class Neighborhood:
    """Kernel influences of one (query points, support points, padded neighbour list) triple.

    Built with numpy on the CPU (faster than torch for these elementwise steps, and the pyramid
    is numpy anyway); the matrices then live on `device`.
    """

    def __init__(
        self,
        queries: np.ndarray,
        support: np.ndarray,
        neighbors: np.ndarray,
        kernel: np.ndarray,
        sigma: float,
        device="cpu",
        dtype=np.float32,
    ):
        num_queries, num_support, num_kernel = len(queries), len(support), len(kernel)
        queries, support, sigma = queries.astype(dtype), support.astype(dtype), dtype(sigma)
        # Real neighbours form a prefix of each row (shadow padding trails).
        real = neighbors < num_support
        counts = real.sum(axis=1)
        neighbor = neighbors[real]
        query = np.repeat(np.arange(num_queries), counts)
        # sigma^2 - ||o - x_k||^2 = 2 o.x_k - |o|^2 + (sigma^2 - |x_k|^2): one [E, 4] @ [4, K] product
        # on the lifted offsets (o, |o|^2). np.take and a row repeat are ~2.5x faster than fancy indexing.
        lifted_offsets = np.empty((len(neighbor), 4), dtype)
        offsets = lifted_offsets[:, :3]
        np.take(support, neighbor, axis=0, out=offsets)
        offsets -= np.repeat(queries, counts, axis=0)
        np.einsum("ij,ij->i", offsets, offsets, out=lifted_offsets[:, 3])
        weights = np.concatenate([2.0 * kernel.T, -np.ones((1, num_kernel))]).astype(dtype)
        bias = (sigma * sigma - (kernel * kernel).sum(axis=1)).astype(dtype)
        # torch's addmm: numpy's matmul is ~20x slower for this tall, 4-wide product.
        slack = torch.addmm(*(torch.from_numpy(a) for a in (bias, lifted_offsets, weights))).numpy()
        entry = np.flatnonzero(slack > 0)
        edge, k = np.divmod(entry, num_kernel)
        values = 1.0 - np.sqrt(np.maximum(sigma * sigma - slack.reshape(-1)[entry], 0)) / sigma
        rows, columns = query[edge], neighbor[edge] * num_kernel + k
        crow = np.zeros(num_queries + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=num_queries), out=crow[1:])
        self.shape = (num_queries, num_support * num_kernel)
        self.device = device
        self.matrix = csr(crow, columns, values, self.shape, device)
        self.values = self.matrix.values()
        self.num_queries, self.num_support, self.num_kernel = num_queries, num_support, num_kernel
        self._parts = (crow, columns, values)
        self._entries = (rows * num_kernel + k, neighbor[edge])
        self._transposed = self._entry_index = None

    def kernel_sums(self, features: torch.Tensor) -> torch.Tensor:
        """[Nq, K] sums over the neighbours of influence x (single-channel) feature."""
        if self._entry_index is None:
            self._entry_index = [torch.from_numpy(a).to(self.device) for a in self._entries]
        target, source = self._entry_index
        sums = features.new_zeros(self.num_queries * self.num_kernel)
        return sums.index_add_(0, target, self.values * features.view(-1)[source]).view(self.num_queries, -1)

    def transposed(self) -> torch.Tensor:
        """S^T as CSR, built on first use: only backward passes need it."""
        if self._transposed is None:
            crow, columns, values = self._parts
            transposed = scipy.sparse.csr_matrix((values, columns, crow), shape=self.shape).tocsc()
            self._transposed = csr(
                transposed.indptr, transposed.indices, transposed.data, self.shape[::-1], self.device
            )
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

    def forward(self, features: torch.Tensor, hood: Neighborhood) -> torch.Tensor:
        if self.in_dim == 1:
            # One input channel (the first layer): sum the weighted inputs per (query, kernel
            # point) first, then apply W, instead of expanding the input to K * Cout channels.
            return hood.kernel_sums(features) @ self.weight[0]
        projected = features @ self.weight.view(self.in_dim, -1)  # [Ns, K * Cout]
        return _SparseProduct.apply(projected.view(-1, self.out_dim), hood)

    def extra_repr(self) -> str:
        return f"{self.in_dim}, {self.out_dim}, kernel_points={self.num_kernel}"
