"""The multi-resolution input pyramid of a KPConv encoder (PREDATOR Sec. 3.2 and appendix).

Level 0 is the voxel-grid downsampled cloud (voxel size V); level l >= 1 holds the barycentres of
the level l-1 points in grid cells of 2^l V. Per level we precompute radius neighbours (sorted by
distance, padded with a shadow index equal to the level's point count, truncated at a limit), the
pooling neighbours of a strided convolution into the level, the nearest-upsampling index back to
the finer level and, at the coarsest level, a k-NN graph of the superpoints.

All grids are aligned to one anchor that is a multiple of the coarsest cell, so the grids of all
levels are nested. Input coordinates are snapped to whole micrometres (far below any LiDAR noise)
and the anchor is computed in those integer units, so translating a cloud by a multiple of the
coarsest cell gives bit-identical local coordinates and therefore identical indices and features;
the points are put in a canonical order first, so the input order does not matter either.
Coordinates are kept local to the anchor so that float32 features never see large map coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from predator_ros.geometry.voxel import voxel_downsample

UNITS_PER_METRE = 1e6  # input coordinates are snapped to micrometres


@dataclass
class Pyramid:
    """Per-level points and indices of one cloud; see the module docstring for the conventions."""

    anchor: np.ndarray  # (3,) float64: local = input-frame coordinates - anchor
    points: list[np.ndarray] = field(default_factory=list)  # level l: (N_l, 3) float64, local frame
    neighbors: list[np.ndarray] = field(default_factory=list)  # level l: (N_l, H_l) into level l
    pools: list[np.ndarray] = field(default_factory=list)  # [l-1]: (N_l, H) into level l-1
    parents: list[np.ndarray] = field(default_factory=list)  # [l-1]: (N_{l-1},) cell in level l
    upsamples: list[np.ndarray] = field(default_factory=list)  # [l-1]: (N_{l-1},) nearest in level l
    superpoint_knn: np.ndarray | None = None  # (N_last, k) into the coarsest level, self first

    @property
    def num_levels(self) -> int:
        return len(self.points)

    @property
    def input_points(self) -> np.ndarray:
        """Voxelised level-0 points in the input frame."""
        return self.points[0] + self.anchor


def clean_cloud(xyz, max_range: float | None = None) -> np.ndarray:
    """(N, 3) float64 copy without non-finite rows and, if max_range is set, points beyond it.

    The range is measured from the input frame's origin (the sensor, for a scan). Coordinates are
    snapped to whole micrometres, so that a translation's round-off cannot change anything later.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"point cloud must have shape (N, 3), got {xyz.shape}")
    keep = np.isfinite(xyz).all(axis=1)
    if max_range is not None:
        keep &= np.einsum("ij,ij->i", xyz, xyz) <= max_range**2
    return np.round(xyz[keep] * UNITS_PER_METRE) / UNITS_PER_METRE


def canonical_order(units: np.ndarray) -> np.ndarray:
    """A permutation that depends only on the set of integer points (not on their input order).

    Sorting by a spatial hash is ~20x cheaper than a lexicographic sort; only exact duplicates
    (identical points, so the order does not matter) and astronomically rare collisions tie.
    """
    key = (units[:, 0] * 73856093) ^ (units[:, 1] * 19349663) ^ (units[:, 2] * 83492791)
    return np.argsort(key)


def grid_subsample(points: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(barycentres of the occupied grid cells sorted by cell key, cell index of each point).

    Expects non-negative local coordinates (cells counted from the anchor).
    """
    keys = np.floor(points / cell).astype(np.int64)
    keys -= keys.min(axis=0)  # round-off may put a point a hair below the anchor
    extent = keys.max(axis=0) + 1
    flat = (keys[:, 0] * extent[1] + keys[:, 1]) * extent[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, weights=points[:, axis], minlength=len(counts)) for axis in range(3)], axis=1)
    return sums / counts[:, None], inverse.reshape(-1)


class LevelIndex:
    """Open3D's hybrid (radius, at most k) and k-NN searches over one level's points.

    Both return neighbours nearest first, like scipy's cKDTree, at about 0.6x its time on 2 cores.
    """

    def __init__(self, points: np.ndarray, radius: float):
        self.num_points = len(points)
        self._search = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(points))
        self._search.hybrid_index(radius)
        self._knn_ready = False  # the k-NN index is built on first use: level 0 never needs it
        self.radius = radius

    def radius_neighbors(self, queries: np.ndarray, limit: int) -> np.ndarray:
        """(Nq, min(limit, Ns)) indices of the nearest points within the radius, nearest first,
        padded with the shadow index Ns."""
        k = max(1, min(int(limit), self.num_points))
        index, _, _ = self._search.hybrid_search(o3d.core.Tensor(queries), self.radius, k)
        index = index.numpy().astype(np.int64).reshape(len(queries), k)
        index[index < 0] = self.num_points
        return index

    def nearest(self, queries: np.ndarray, k: int) -> np.ndarray:
        """(Nq, k) indices of the k nearest points, nearest first."""
        if not self._knn_ready:
            self._knn_ready = self._search.knn_index()
        index, _ = self._search.knn_search(o3d.core.Tensor(queries), k)
        return index.numpy().astype(np.int64).reshape(len(queries), k)


def level_radius(voxel_size: float, conv_radius: float, level: int) -> float:
    """Convolution radius at a level: conv_radius voxels at level 0, doubling per level."""
    return conv_radius * voxel_size * 2.0**level


def subsample_levels(xyz: np.ndarray, voxel_size: float, num_levels: int):
    """(anchor, [level points], [parent cells]) of a cleaned cloud: voxel grid at V, then
    barycentres at 2^l V."""
    if len(xyz) == 0:
        raise ValueError("point cloud is empty (after removing non-finite and out-of-range points)")
    units = np.round(xyz * UNITS_PER_METRE).astype(np.int64)
    cell = int(round(voxel_size * 2.0 ** (num_levels - 1) * UNITS_PER_METRE))
    anchor_units = units.min(axis=0) // cell * cell
    anchor = anchor_units / UNITS_PER_METRE
    local_units = units - anchor_units
    # The voxel grid breaks ties between equidistant points by input order: make it canonical.
    local = local_units[canonical_order(local_units)] / UNITS_PER_METRE
    points, parents = [voxel_downsample(local, voxel_size)], []
    for level in range(1, num_levels):
        barycentres, parent = grid_subsample(points[-1], voxel_size * 2.0**level)
        points.append(barycentres)
        parents.append(parent)
    return anchor, points, parents


def build_pyramid(
    xyz,
    voxel_size: float,
    num_levels: int,
    conv_radius: float,
    neighbor_limits: Sequence[int],
    superpoint_knn: int,
    max_range: float | None = None,
) -> Pyramid:
    """The full pyramid of one raw cloud (any order, may contain NaNs), in the input frame.

    neighbor_limits[l] truncates the neighbours of level l and the pooling neighbours of the
    strided convolution from level l into level l+1 (same radius, same support density).
    """
    if len(neighbor_limits) != num_levels:
        raise ValueError(f"need {num_levels} neighbour limits, got {len(neighbor_limits)}")
    anchor, points, parents = subsample_levels(clean_cloud(xyz, max_range), voxel_size, num_levels)
    pyramid = Pyramid(anchor=anchor, points=points, parents=parents)
    indices = [
        LevelIndex(level_points, level_radius(voxel_size, conv_radius, level))
        for level, level_points in enumerate(points)
    ]
    for level in range(num_levels):
        pyramid.neighbors.append(indices[level].radius_neighbors(points[level], neighbor_limits[level]))
        if level + 1 < num_levels:
            pyramid.pools.append(indices[level].radius_neighbors(points[level + 1], neighbor_limits[level]))
            pyramid.upsamples.append(indices[level + 1].nearest(points[level], 1)[:, 0])
    coarse = points[-1]
    pyramid.superpoint_knn = indices[-1].nearest(coarse, min(superpoint_knn, len(coarse)))
    return pyramid


def neighbor_counts(
    xyz, voxel_size: float, num_levels: int, conv_radius: float, max_range: float | None = None
) -> list[np.ndarray]:
    """Untruncated neighbour counts per level (for calibrating the neighbour limits)."""
    _, points, _ = subsample_levels(clean_cloud(xyz, max_range), voxel_size, num_levels)
    return [
        cKDTree(p).query_ball_point(p, level_radius(voxel_size, conv_radius, level), return_length=True, workers=-1)
        for level, p in enumerate(points)
    ]
