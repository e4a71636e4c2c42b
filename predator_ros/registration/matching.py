"""Putative correspondences from nearest neighbours in descriptor space."""

from __future__ import annotations

import numpy as np

# Rows per block of the distance matrix: 256 x 20k float32 (20 MB) stays cache-friendly.
_BLOCK = 256


def nearest_neighbours_both_ways(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(nearest target of each source row, nearest source of each target row), Euclidean.

    Exact blockwise brute force, one in-place pass over the squared-distance matrix serving both
    directions: in 32-33 dimensions a k-d tree degenerates (20k x 20k random 33-d on 2 shared
    cores, same moment: 0.9 s both ways here, 27 s one way with scipy's cKDTree).
    """
    # Distances are translation invariant; centring shrinks |a|^2 + |b|^2 - 2ab and with it the
    # float32 cancellation error (FPFH histograms are all positive, norms ~200).
    centre = np.asarray(target, dtype=np.float64).mean(axis=0)
    source = (np.asarray(source, dtype=np.float64) - centre).astype(np.float32)
    target = (np.asarray(target, dtype=np.float64) - centre).astype(np.float32)
    source_sq = np.einsum("ij,ij->i", source, source)
    target_sq = np.einsum("ij,ij->i", target, target)
    source_to_target = np.empty(len(source), dtype=np.int64)
    best = np.full(len(target), np.inf, dtype=np.float32)
    best_block = np.zeros(len(target), dtype=np.int64)
    buffer = np.empty((min(_BLOCK, len(source)), len(target)), dtype=np.float32)
    for start in range(0, len(source), _BLOCK):
        block = source[start : start + _BLOCK]
        distance = buffer[: len(block)]
        np.matmul(block, target.T, out=distance)
        distance *= -2.0
        distance += target_sq
        distance += source_sq[start : start + len(block), None]
        source_to_target[start : start + len(block)] = np.argmin(distance, axis=1)
        # A column-wise min vectorises and argmin along axis 0 does not (7x slower at 10k columns),
        # so the pass keeps each target's best block and the rows are found in that block afterwards.
        column_best = distance.min(axis=0)
        better = column_best < best
        best[better] = column_best[better]
        best_block[better] = start
    target_to_source = np.zeros(len(target), dtype=np.int64)
    for start in np.unique(best_block):
        columns = np.flatnonzero(best_block == start)
        block = source[start : start + _BLOCK]
        distance = source_sq[start : start + len(block)] - 2.0 * (target[columns] @ block.T)
        target_to_source[columns] = start + np.argmin(distance, axis=1)
    return source_to_target, target_to_source


def match_features(source_descriptors: np.ndarray, target_descriptors: np.ndarray, mutual: bool) -> np.ndarray:
    """(K, 2) [source, target] index pairs: mutual nearest neighbours, or the union of both
    directions (deduplicated, sorted) when `mutual` is False. Symmetric in source and target."""
    if len(source_descriptors) == 0 or len(target_descriptors) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    source_to_target, target_to_source = nearest_neighbours_both_ways(source_descriptors, target_descriptors)
    forward = np.stack([np.arange(len(source_descriptors)), source_to_target], axis=1)
    if mutual:
        return forward[target_to_source[source_to_target] == forward[:, 0]]
    backward = np.stack([target_to_source, np.arange(len(target_descriptors))], axis=1)
    return np.unique(np.concatenate([forward, backward]), axis=0)
