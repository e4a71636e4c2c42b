"""The scan statistics that compare real and synthetic scans (predator_ros/data/synthetic/realism.py), on a scene
whose answers are known: flat ground with 1 cm of noise, a car-sized box, a wall and a scattered blob."""

from __future__ import annotations

import numpy as np

from predator_ros.data.synthetic.realism import classify, ground_mask, ground_noise_cm


def box_surface(rng, centre, size, count):
    """Points on the faces of an axis-aligned box (x, y, z sizes), roughly even."""
    points = rng.uniform(-0.5, 0.5, (count, 3)) * size
    face = rng.integers(0, 3, count)
    points[np.arange(count), face] = np.sign(rng.uniform(-1, 1, count)) * 0.5 * np.asarray(size)[face]
    return points + centre


def scene():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-25, 25, (60000, 2))
    ground = np.column_stack([xy, -1.7 + rng.normal(0, 0.01, len(xy))])
    car = box_surface(rng, (8.0, 3.0, -0.95), (4.5, 1.8, 1.5), 4000)
    wall = np.column_stack([rng.uniform(-5, 5, 4000), np.full(4000, 15.0), rng.uniform(-1.7, 1.3, 4000)])
    blob = rng.normal((-8.0, -6.0, 1.5), 0.8, (4000, 3))  # a bush: points everywhere in its volume
    return ground, car, wall, blob


def test_ground_noise_is_the_planar_residual_and_the_rings_offsets_are_separated():
    ground, *_ = scene()
    ring = np.arange(len(ground)) % 4  # every cell holds every ring
    total, within = ground_noise_cm(ground, ring)
    assert 0.9 < total < 1.1 and 0.9 < within < 1.1
    shifted = ground.copy()
    shifted[:, 2] += np.where(ring % 2, 0.02, -0.02)  # lasers that disagree by 4 cm
    total, within = ground_noise_cm(shifted, ring)
    assert 2.0 < total < 2.5 and 0.9 < within < 1.1  # hypot(1, 2) cm, and the 1 cm along each laser


def test_classes_find_the_ground_the_car_and_the_scattered_blob_but_not_the_wall():
    ground, car, wall, blob = scene()
    points = np.concatenate([ground, car, wall, blob])
    assert ground_mask(points)[: len(ground)].mean() > 0.98 and not ground_mask(points)[-len(blob) :].any()
    shares = classify(points)
    assert shares["ground"] > 0.6 and shares["car"] > 0.005 and shares["vegetation"] > 0.02  # the car: 35 m2
    assert classify(np.concatenate([ground, wall]))["vegetation"] < 0.01  # a wall is planar, no vegetation
    assert classify(np.concatenate([ground, blob]))["car"] == 0.0
