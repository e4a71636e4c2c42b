"""Spinning LiDAR model: beam layout presets, ray casting with Open3D, and the sensor effects that
make a scan look real: range noise, random and physics-based dropouts, pass-through of foliage and
glass, and reflectance from material, incidence angle and noise.

A return is detected with probability 1 - exp(-P / P0) where P = reflectance * cos(incidence) / r^2
is the received power: dark asphalt at grazing angles fades out at 30-60 m, walls reach 100 m+.
The scan is taken at one instant (no motion distortion); points are in the sensor frame (x forward,
y left, z up) ordered beam by beam, top beam first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from predator_ros.data.synthetic.materials import MATERIALS

DETECTION_POWER = 7e-6  # P0: reflectance * cos / m^2 at which 63 % of returns are detected


@dataclass(frozen=True)
class LidarConfig:
    name: str
    elevations_deg: tuple[float, ...]  # one per beam
    azimuth_step_deg: float = 0.2
    max_range: float = 120.0
    min_range: float = 1.0
    range_noise: float = 0.02  # m, 1 sigma
    dropout: float = 0.07  # random loss of a return, independent of the scene
    sensor_height: float = 1.73  # m above the ground, as on the KITTI car

    @property
    def beams(self) -> int:
        return len(self.elevations_deg)

    @property
    def columns(self) -> int:
        return int(round(360.0 / self.azimuth_step_deg))


PRESETS = {
    # HDL-64E as on KITTI: upper block of 32 lasers +2..-8.33 deg, lower block -8.83..-24.8 deg.
    "hdl64": LidarConfig(
        "hdl64", tuple(np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)]).round(3))
    ),
    "hdl32": LidarConfig("hdl32", tuple(np.linspace(10.67, -30.67, 32).round(3)), max_range=100.0),
    "vlp16": LidarConfig("vlp16", tuple(np.linspace(15.0, -15.0, 16).round(3)), max_range=100.0),
}
BEAMS_TO_PRESET = {64: "hdl64", 32: "hdl32", 16: "vlp16"}


def lidar_preset(name_or_beams: str | int) -> LidarConfig:
    """A preset by name ('hdl64', 'hdl32', 'vlp16') or beam count (64, 32, 16)."""
    key = BEAMS_TO_PRESET.get(int(name_or_beams), "") if str(name_or_beams).isdigit() else str(name_or_beams)
    if key not in PRESETS:
        raise ValueError(
            f"unknown LiDAR {name_or_beams!r}; choose one of {sorted(PRESETS)} or beams {sorted(BEAMS_TO_PRESET)}"
        )
    return PRESETS[key]


_PASS_PROBABILITY = np.array([m.pass_probability for m in MATERIALS])
_EXTRA_NOISE = np.array([m.extra_noise for m in MATERIALS])


class Lidar:
    def __init__(self, config: LidarConfig):
        self.config = config

    def directions(self, phase: float) -> np.ndarray:
        """Unit ray directions (beams * columns, 3) in the sensor frame, beam-major; `phase` in [0, 1)
        shifts the azimuths by a fraction of a step, as the spin is not synchronised to the scan."""
        c = self.config
        elevation = np.radians(np.asarray(c.elevations_deg))[:, None]
        azimuth = np.radians((np.arange(c.columns) + phase) * c.azimuth_step_deg)[None, :]
        return np.stack(
            [
                np.cos(elevation) * np.cos(azimuth),
                np.cos(elevation) * np.sin(azimuth),
                np.sin(elevation) * np.ones_like(azimuth),
            ],
            -1,
        ).reshape(-1, 3)

    def scan(self, world, T_world_sensor: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Points (N, 4) float32 (x, y, z, reflectance) in the sensor frame."""
        import open3d as o3d

        c = self.config
        directions = self.directions(rng.random())
        world_dirs = directions @ T_world_sensor[:3, :3].T
        origin = T_world_sensor[:3, 3]
        scene = world.scene()
        distance = np.zeros(len(directions))
        hit_range = np.full(len(directions), np.inf)
        primitive = np.zeros(len(directions), dtype=np.int64)
        normal = np.zeros((len(directions), 3))
        pending = np.arange(len(directions))
        for _ in range(3):  # first surface, then up to two pass-throughs (leaves, glass, fences)
            rays = np.hstack([origin + distance[pending, None] * world_dirs[pending], world_dirs[pending]])
            result = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
            t = result["t_hit"].numpy().astype(np.float64)
            hit = np.isfinite(t) & (distance[pending] + t <= c.max_range)
            pending, t = pending[hit], t[hit]
            hit_range[pending] = distance[pending] + t
            primitive[pending] = result["primitive_ids"].numpy()[hit]
            normal[pending] = result["primitive_normals"].numpy()[hit]
            passes = rng.random(len(pending)) < _PASS_PROBABILITY[world.material[primitive[pending]]]
            hit_range[pending[passes]] = np.inf
            pending = pending[passes]
            distance[pending] += t[passes] + 0.05  # restart just behind the porous surface
            if len(pending) == 0:
                break
        keep = np.isfinite(hit_range) & (hit_range >= c.min_range)
        r, prim, n, dirs = hit_range[keep], primitive[keep], normal[keep], directions[keep]
        cosine = np.abs(np.einsum("ij,ij->i", n, world_dirs[keep]))
        base = world.reflectance[prim].astype(np.float64)
        power = base * np.maximum(cosine, 0.02) / r**2
        detected = (rng.random(len(r)) < 1 - np.exp(-power / DETECTION_POWER)) & (rng.random(len(r)) >= c.dropout)
        material = world.material[prim]
        noisy = r + rng.normal(0, 1, len(r)) * np.hypot(c.range_noise, _EXTRA_NOISE[material])
        reflectance = np.clip(base * (0.35 + 0.65 * cosine) + rng.normal(0, 0.02, len(r)), 0.0, 1.0)
        points = np.column_stack([dirs * noisy[:, None], reflectance])[detected]
        return points.astype(np.float32)
