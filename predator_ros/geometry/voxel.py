"""Voxel-grid downsampling, the first step of every pipeline (PREDATOR Sec. 3.2, voxel size V)."""

from __future__ import annotations

import numpy as np


def voxel_keys(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """Integer voxel coordinates (N, 3) of each point; floor keeps cells aligned to the origin."""
    if voxel_size <= 0:
        raise ValueError(f"voxel_size must be positive, got {voxel_size}")
    return np.floor(points / voxel_size).astype(np.int64)


def _pack_keys(keys: np.ndarray) -> np.ndarray:
    """One int64 per voxel that sorts like the (x, y, z) rows: np.unique on it is much faster."""
    keys = keys - keys.min(axis=0)
    extent = keys.max(axis=0) + 1
    if float(extent[0]) * float(extent[1]) * float(extent[2]) >= 2.0**62:
        raise ValueError("cloud too large for the voxel size: its grid does not fit in int64 keys")
    return (keys[:, 0] * extent[1] + keys[:, 1]) * extent[2] + keys[:, 2]


def voxel_downsample(points: np.ndarray, voxel_size: float, *, return_index: bool = False):
    """Keep one point per occupied voxel: the point nearest the voxel's barycentre.

    Picking an input point (not the barycentre) keeps every output point on a real surface and
    lets callers carry per-point attributes (intensity) along through `return_index`. The output
    is sorted by voxel key, so it is deterministic and independent of the input order.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if len(points) == 0:
        index = np.zeros(0, dtype=np.int64)
        return (points[:0], index) if return_index else points[:0]
    keys = voxel_keys(points, voxel_size)
    _, inverse, counts = np.unique(_pack_keys(keys), return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, points)
    barycentres = sums / counts[:, None]
    distance = np.linalg.norm(points - barycentres[inverse], axis=1)
    # Sort by (voxel, distance) and take the first point of each voxel.
    order = np.lexsort((distance, inverse))
    first = np.ones(len(order), dtype=bool)
    first[1:] = inverse[order[1:]] != inverse[order[:-1]]
    index = order[first]
    return (points[index], index) if return_index else points[index]
