"""Voxel-grid downsampling: one input point per occupied voxel, the one nearest the voxel's barycentre."""

import numpy as np

from predator_ros.geometry.voxel import voxel_downsample, voxel_keys


def test_each_occupied_voxel_keeps_its_point_nearest_the_barycentre_in_key_order():
    rng = np.random.default_rng(4)
    points = np.vstack([rng.normal(0.0, 3.0, (3000, 3)), rng.uniform(-0.2, 0.2, (50, 3))])
    kept, index = voxel_downsample(points, 0.5, return_index=True)
    keys = voxel_keys(points, 0.5)
    occupied = np.unique(keys, axis=0)
    assert len(kept) == len(occupied) and np.array_equal(kept, points[index])
    assert np.array_equal(voxel_keys(kept, 0.5), occupied)  # one per voxel, sorted like the keys
    for key, chosen in zip(occupied[::25], index[::25]):  # brute force on a sample of voxels
        members = np.flatnonzero((keys == key).all(axis=1))
        distance = np.linalg.norm(points - points[members].mean(axis=0), axis=1)
        assert chosen in members and distance[chosen] <= distance[members].min() + 1e-12  # ties: either


def test_an_empty_cloud_gives_an_empty_cloud():
    kept, index = voxel_downsample(np.zeros((0, 3)), 0.3, return_index=True)
    assert kept.shape == (0, 3) and index.shape == (0,)
