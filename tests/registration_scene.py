"""A constructed street-like scene for registration tests (no LiDAR simulation, no shadows).

Ground with gentle relief, boxy buildings of random size and poles, sampled at ~0.3-0.5 m like a
voxelised scan; a "scan" is the part within range of a sensor pose, in the sensor frame.
"""

from __future__ import annotations

import numpy as np

from predator_ros.geometry.transforms import from_xyz_rpy, invert, transform_points


def _surface(rng, corner, u, v, spacing):
    """Points on the parallelogram corner + a*u + b*v, about one per spacing^2."""
    count = max(1, int(np.linalg.norm(u) * np.linalg.norm(v) / spacing**2))
    a, b = rng.random((2, count, 1))
    return corner + a * u + b * v


def street_scene(
    seed: int = 0, half_extent: float = 45.0, buildings: int = 40, poles: int = 40, spacing: float = 0.4
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    parts = []
    ground = _surface(
        rng,
        np.array([-half_extent, -half_extent, 0.0]),
        np.array([2 * half_extent, 0, 0]),
        np.array([0, 2 * half_extent, 0]),
        spacing * 1.3,
    )
    ground[:, 2] = 0.3 * np.sin(ground[:, 0] / 9.0) * np.cos(ground[:, 1] / 13.0)
    parts.append(ground)
    for _ in range(buildings):
        centre = rng.uniform(-half_extent, half_extent, 2)
        size_x, size_y = rng.uniform(2.0, 10.0, 2)
        height = rng.uniform(2.5, 12.0)
        yaw = rng.uniform(0, np.pi)
        ex = np.array([np.cos(yaw), np.sin(yaw), 0.0]) * size_x
        ey = np.array([-np.sin(yaw), np.cos(yaw), 0.0]) * size_y
        ez = np.array([0.0, 0.0, height])
        base = np.array([*centre, 0.0]) - (ex + ey) / 2
        for corner, edge in ((base, ex), (base, ey), (base + ex, ey), (base + ey, ex)):
            parts.append(_surface(rng, corner, edge, ez, spacing))
        parts.append(_surface(rng, base + ez, ex, ey, spacing))
    for _ in range(poles):
        x, y = rng.uniform(-half_extent, half_extent, 2)
        height = rng.uniform(3.0, 7.0)
        count = int(height * 2 * np.pi * 0.15 / spacing**2) + 20
        angle, z = rng.uniform(0, 2 * np.pi, count), rng.uniform(0, height, count)
        parts.append(np.stack([x + 0.15 * np.cos(angle), y + 0.15 * np.sin(angle), z], axis=1))
    return np.concatenate(parts)


def scan(
    world: np.ndarray, T_world_sensor: np.ndarray, max_range: float, noise: float = 0.02, seed: int = 0
) -> np.ndarray:
    """Points within max_range of the sensor, in the sensor frame, with Gaussian noise."""
    local = transform_points(invert(T_world_sensor), world)
    local = local[np.linalg.norm(local[:, :2], axis=1) < max_range]
    return local + np.random.default_rng(seed).normal(0.0, noise, local.shape)


def scan_pair(seed: int = 0, offset=(6.0, 2.0), yaw: float = 0.0, max_range: float = 30.0):
    """(source, target, T_target_source): two scans of one scene, the source sensor displaced."""
    world = street_scene(seed)
    T_world_target = from_xyz_rpy(0.0, 0.0, 1.7, 0.0, 0.0, 0.0)
    T_world_source = from_xyz_rpy(offset[0], offset[1], 1.7, 0.0, 0.0, yaw)
    source = scan(world, T_world_source, max_range, seed=seed + 1)
    target = scan(world, T_world_target, max_range, seed=seed + 2)
    return source, target, invert(T_world_target) @ T_world_source
