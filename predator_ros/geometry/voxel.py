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
    keys = keys - np.array([keys[:, d].min() for d in range(3)])  # per column: a reduction over axis 0 is slower
    extent = np.array([keys[:, d].max() for d in range(3)]) + 1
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
    # One stable sort by voxel makes each voxel a run of points in input order; barycentres and the nearest point are
    # then per-run reductions (np.unique with np.add.at and a lexsort took twice as long on a 120 k-point scan), done
    # coordinate by coordinate (arithmetic on (N, 3) rows along axis 1 took half of the time).
    packed = _pack_keys(voxel_keys(points, voxel_size))
    order = np.argsort(packed, kind="stable")
    sorted_keys = packed[order]
    run_start = np.ones(len(order), dtype=bool)
    run_start[1:] = sorted_keys[1:] != sorted_keys[:-1]
    starts = np.flatnonzero(run_start)
    voxel = np.cumsum(run_start) - 1
    counts = np.diff(np.append(starts, len(order)))
    squared_distance = np.zeros(len(order))
    for d in range(3):
        coordinate = points[order, d]
        squared_distance += (coordinate - (np.add.reduceat(coordinate, starts) / counts)[voxel]) ** 2
    # The nearest point of each voxel to its barycentre; of equally near ones, the first in input order.
    nearest = np.flatnonzero(squared_distance == np.minimum.reduceat(squared_distance, starts)[voxel])
    first = np.ones(len(nearest), dtype=bool)
    first[1:] = voxel[nearest[1:]] != voxel[nearest[:-1]]
    index = order[nearest[first]]
    return (points[index], index) if return_index else points[index]
