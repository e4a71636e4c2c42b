"""The input pyramid: nested grids, sorted/padded/truncated neighbours, invariances, calibration."""

import numpy as np
import pytest
from registration_scene import scan_pair
from scipy.spatial import cKDTree

from predator_ros.geometry.pyramid import build_pyramid, clean_cloud, level_radius, neighbor_counts
from predator_ros.model import ModelConfig, calibrate_neighbor_limits, with_neighbor_limits

V, LEVELS, RADIUS, LIMITS, KNN = 0.3, 4, 4.25, [20, 25, 30, 35], 10


def pyramid_of(xyz, limits=LIMITS, max_range=None):
    return build_pyramid(xyz, V, LEVELS, RADIUS, limits, KNN, max_range)


@pytest.fixture(scope="module")
def cloud():
    return scan_pair(seed=1, max_range=12.0)[0]


@pytest.fixture(scope="module")
def pyramid(cloud):
    return pyramid_of(cloud)


def test_levels_are_nested_barycentres(pyramid):
    assert [len(p) for p in pyramid.points] == sorted((len(p) for p in pyramid.points), reverse=True)
    cells = pyramid.anchor / (V * 2 ** (LEVELS - 1))
    assert np.allclose(cells, np.round(cells), atol=1e-9)
    for level in range(1, LEVELS):
        fine, coarse, parent = pyramid.points[level - 1], pyramid.points[level], pyramid.parents[level - 1]
        cell = V * 2**level
        assert np.array_equal(np.floor(fine / cell), np.floor(coarse[parent] / cell))
        sums = np.zeros_like(coarse)
        np.add.at(sums, parent, fine)
        assert np.allclose(sums / np.bincount(parent)[:, None], coarse, atol=1e-9)
    level0_keys = np.floor(pyramid.points[0] / V)
    assert len(np.unique(level0_keys, axis=0)) == len(level0_keys)  # one point per voxel


def test_neighbors_sorted_padded_truncated(pyramid):
    for level in range(LEVELS):
        points, neighbors = pyramid.points[level], pyramid.neighbors[level]
        radius, shadow = level_radius(V, RADIUS, level), len(points)
        assert neighbors.shape == (len(points), min(LIMITS[level], len(points)))
        real = neighbors < shadow
        assert np.all(real[:, 0]) and not np.any(np.diff(real.astype(int), axis=1) > 0)  # padding trails
        distance = np.linalg.norm(points[np.minimum(neighbors, shadow - 1)] - points[:, None], axis=-1)
        assert np.all(distance[real] <= radius + 1e-9)
        assert np.all(np.diff(np.where(real, distance, 2 * radius), axis=1) >= -1e-12)
        true_counts = cKDTree(points).query_ball_point(points, radius, return_length=True)
        assert np.array_equal(real.sum(axis=1), np.minimum(true_counts, neighbors.shape[1]))
        assert np.array_equal(neighbors[:, 0], np.arange(len(points)))  # nearest is the point itself


def test_pools_upsamples_and_superpoint_graph(pyramid):
    for level in range(1, LEVELS):
        fine, coarse = pyramid.points[level - 1], pyramid.points[level]
        pool = pyramid.pools[level - 1]
        real = pool < len(fine)
        distance = np.linalg.norm(fine[np.minimum(pool, len(fine) - 1)] - coarse[:, None], axis=-1)
        assert np.all(real[:, 0]) and np.all(distance[real] <= level_radius(V, RADIUS, level - 1) + 1e-9)
        brute = np.argmin(np.linalg.norm(fine[:, None] - coarse[None], axis=-1), axis=1)
        chosen = np.linalg.norm(fine - coarse[pyramid.upsamples[level - 1]], axis=1)
        assert np.allclose(chosen, np.linalg.norm(fine - coarse[brute], axis=1))
    knn, coarse = pyramid.superpoint_knn, pyramid.points[-1]
    assert knn.shape == (len(coarse), min(KNN, len(coarse))) and np.array_equal(knn[:, 0], np.arange(len(coarse)))


def test_translation_by_coarsest_cell_changes_nothing_but_the_anchor(cloud, pyramid):
    shift = V * 2 ** (LEVELS - 1) * np.array([3, -7, 2])
    moved = pyramid_of(cloud + shift)
    assert np.allclose(moved.anchor - pyramid.anchor, shift, atol=1e-9)
    for name in ("neighbors", "pools", "parents", "upsamples"):
        for a, b in zip(getattr(pyramid, name), getattr(moved, name)):
            assert np.array_equal(a, b), name
    assert np.array_equal(pyramid.superpoint_knn, moved.superpoint_knn)
    for a, b in zip(pyramid.points, moved.points):
        assert np.array_equal(a, b)  # local coordinates are bit-identical


def test_input_order_does_not_matter(cloud, pyramid):
    shuffled = pyramid_of(cloud[np.random.default_rng(0).permutation(len(cloud))])
    for name in ("points", "neighbors", "pools", "parents", "upsamples"):
        for a, b in zip(getattr(pyramid, name), getattr(shuffled, name)):
            assert np.array_equal(a, b), name


def test_cleaning_drops_nonfinite_and_far_points(cloud):
    dirty = np.concatenate([cloud, [[np.nan, 0, 0], [np.inf, 1, 1], [100.0, 0, 0]]])
    assert len(clean_cloud(dirty)) == len(cloud) + 1
    cropped = clean_cloud(dirty, max_range=8.0)
    assert np.all(np.linalg.norm(cropped, axis=1) <= 8.0) and len(cropped) < len(cloud)
    assert np.array_equal(pyramid_of(dirty, max_range=50.0).points[0], pyramid_of(cloud).points[0])
    with pytest.raises(ValueError, match="empty"):
        pyramid_of(np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match="shape"):
        pyramid_of(np.zeros((5, 2)))


def test_calibrated_limits_follow_the_quantile(cloud):
    cfg = ModelConfig.cpu_lean()
    counts = neighbor_counts(cloud, cfg.voxel_size, cfg.num_levels, cfg.conv_radius, cfg.max_range)
    maxima = calibrate_neighbor_limits([cloud], cfg, quantile=1.0)
    assert maxima == [int(c.max()) for c in counts]
    medians = calibrate_neighbor_limits([cloud, cloud], cfg, quantile=0.5)
    assert all(m <= x for m, x in zip(medians, maxima)) and medians[0] < maxima[0]
    frozen = with_neighbor_limits(cfg, medians)
    assert frozen.neighbor_limits == medians and cfg.neighbor_limits != medians
    with pytest.raises(ValueError):
        calibrate_neighbor_limits([], cfg)
