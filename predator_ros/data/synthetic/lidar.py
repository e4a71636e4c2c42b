"""Spinning LiDAR model: beam layout presets, ray casting with Open3D, and the sensor effects that
make a scan look real: range noise, random and physics-based dropouts, pass-through of foliage and
glass, and reflectance from material, incidence angle and noise.

A return is detected with probability 1 - exp(-P / P0) where P = reflectance * cos(incidence) / r^2
is the received power: dark asphalt at grazing angles fades out at 30-60 m, walls reach 100 m+.
Points are in the sensor frame (x forward, y left, z up) ordered beam by beam, top beam first.

By default the scan is taken at one instant. Given the pose at the end of the sweep, it is swept
instead: the head turns clockwise (seen from above) from behind the car once per scan period, each
azimuth column is cast from the pose at its firing time, and its points stay in the sensor frame of
that instant, as a real sweep that is not deskewed reports them against the one stamp pose.
Moving objects (a per-scan `DynamicScene`) are cast as well; the nearer hit wins, and they are opaque.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from predator_ros.data.synthetic.materials import MATERIALS
from predator_ros.geometry.transforms import interpolate_transform

DETECTION_POWER = 7e-6  # P0: reflectance * cos / m^2 at which 63 % of returns are detected
SWEEP_START_AZIMUTH_DEG = 180.0  # the sweep starts (and ends) behind the car, its seam out of the forward view


def sweep_fraction_at(azimuth_deg: np.ndarray) -> np.ndarray:
    """Share of the scan period elapsed when the head points at `azimuth_deg` (counter-clockwise from x)."""
    return np.mod(SWEEP_START_AZIMUTH_DEG - azimuth_deg, 360.0) / 360.0


def sweep_times(points: np.ndarray, period: float) -> np.ndarray:
    """Firing time of each point (N,) of a swept scan, in s after its stamp, as a driver's per-point time field
    reports it: a point stays in the sensor frame of its firing, so its azimuth there is its column's."""
    return sweep_fraction_at(np.degrees(np.arctan2(points[:, 1], points[:, 0]))) * period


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
    # Options measured on real scans (docs/DATA.md, 'Real scans against the generator'); their defaults change
    # nothing, so every existing sequence stays the file it was.
    beam_heights_m: tuple[float, ...] | None = None  # each beam's origin above the sensor origin (m)
    laser_range_bias: float = 0.0  # m, 1 sigma of a constant range offset per laser (calibration error)
    detection_power: float = DETECTION_POWER  # P0 of the detection probability 1 - exp(-P / P0)
    intensity_gamma: float = 1.0  # reported intensity = reflectance ** gamma (< 1 brightens dark surfaces) ...
    intensity_floor: float = 0.0  # ... and 0 below this
    ego_box: tuple[float, float, float, float] | None = None  # the car under the sensor: behind, ahead, half
    # width, depth below the sensor of its roof (m); a ray that reaches the roof plane over it returns nothing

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
    # Ouster OS1-128-like: 128 beams evenly over +-22.5 deg, 1024 columns (0.35 deg), noisier ranges.
    "os128": LidarConfig(
        "os128", tuple(np.linspace(22.5, -22.5, 128).round(3)), 360.0 / 1024, max_range=100.0, range_noise=0.03
    ),
    # Ouster OS1-64-like: 64 beams evenly over +-16.6 deg, 1024 columns.
    "os64": LidarConfig(
        "os64", tuple(np.linspace(16.6, -16.6, 64).round(3)), 360.0 / 1024, max_range=100.0, range_noise=0.03
    ),
    # Quanergy M8-like: 8 beams evenly over +3..-17 deg. In no training or test sequence: the unseen sensor of
    # `predator-ros adapt`'s measurement (docs/BENCHMARKS.md, "Adapt to an unseen sensor").
    "m8": LidarConfig("m8", tuple(np.linspace(3.0, -17.0, 8).round(3)), max_range=100.0),
    # Hesai Pandar40-like: +7..-16 deg, 1/3 deg apart between +2 and -6 deg (near the horizon), 1 deg elsewhere.
    "pandar40": LidarConfig(
        "pandar40",
        tuple(
            np.concatenate([np.arange(7.0, 2.5, -1.0), np.linspace(2.0, -6.0, 25), np.arange(-7.0, -16.5, -1.0)]).round(
                3
            )
        ),
    ),
}
# Measured on the real scans of ../shared/real (KITTI HDL-64E: udacity/SFND_Lidar_Obstacle_Detection and
# url-kaist/patchwork-plusplus, CC BY-NC-SA 3.0; HDL-32E: koide3/small_gicp, MIT) with
# `predator-ros benchmark sensor-realism`: each laser's elevation and origin height from a line fit of its points'
# height over their horizontal distance, the columns from the fullest rings; noise, dropouts, detection power,
# intensity and the car under the sensor chosen so that the statistics there match.
HDL64_MEASURED_ELEVATIONS = (
    1.94, 1.57, 1.30, 0.87, 0.58, 0.18, -0.09, -0.45, -0.80, -1.20, -1.49, -1.83, -2.21, -2.55, -2.87, -3.24,
    -3.54, -3.94, -4.22, -4.59, -4.92, -5.25, -5.61, -5.96, -6.33, -6.68, -7.00, -7.29, -7.68, -8.06, -8.32, -8.72,
    -9.03, -9.58, -10.07, -10.48, -10.97, -11.61, -12.13, -12.58, -13.05, -13.50, -14.06, -14.61, -15.20, -15.67,
    -16.19, -16.56, -17.19, -17.73, -18.33, -18.79, -19.32, -19.74, -20.23, -20.79, -21.32, -21.93, -22.44, -22.86,
    -23.32, -23.97, -24.51, -25.00,
)  # fmt: skip
PRESETS["hdl64_measured"] = replace(
    PRESETS["hdl64"],
    name="hdl64_measured",
    elevations_deg=HDL64_MEASURED_ELEVATIONS,
    azimuth_step_deg=360.0 / 2150,
    beam_heights_m=(0.20,) * 32 + (0.12,) * 32,  # the upper block sits above the lower one
    range_noise=0.04,
    laser_range_bias=0.065,
    dropout=0.05,
    detection_power=7e-7,  # far dark ground still returns: a tenth of the default P0
    intensity_gamma=0.7,
    intensity_floor=0.15,  # KITTI reports 14 % of the returns as 0
    ego_box=(0.85, 0.5, 0.55, 0.3),  # hides the 4 lowest lasers behind and beside the car
)
PRESETS["hdl32_measured"] = replace(
    PRESETS["hdl32"], name="hdl32_measured", azimuth_step_deg=360.0 / 2180, laser_range_bias=0.045, dropout=0.02
)
BEAMS_TO_PRESET = {64: "hdl64", 32: "hdl32", 16: "vlp16", 128: "os128", 40: "pandar40"}


def lidar_preset(
    name_or_beams: str | int, sensor_height: float | None = None, range_noise: float | None = None
) -> LidarConfig:
    """A preset by name (see `PRESETS`) or beam count (64, 32, 16, 128, 40; os64 by name only), mounted
    `sensor_height` m above the ground and with `range_noise` m (1 sigma) where given, else the preset's."""
    key = BEAMS_TO_PRESET.get(int(name_or_beams), "") if str(name_or_beams).isdigit() else str(name_or_beams)
    if key not in PRESETS:
        raise ValueError(
            f"unknown LiDAR {name_or_beams!r}; choose one of {sorted(PRESETS)} or beams {sorted(BEAMS_TO_PRESET)}"
        )
    overrides = {"sensor_height": sensor_height, "range_noise": range_noise}
    return replace(PRESETS[key], **{name: value for name, value in overrides.items() if value is not None})


_PASS_PROBABILITY = np.array([m.pass_probability for m in MATERIALS])
_EXTRA_NOISE = np.array([m.extra_noise for m in MATERIALS])


@dataclass(frozen=True)
class DynamicScene:
    """Moving objects at one scan's time: their own ray-casting scene and per-triangle material ids and
    reflectance (like World's)."""

    scene: object  # open3d.t.geometry.RaycastingScene
    material: np.ndarray  # (T,) uint8
    reflectance: np.ndarray  # (T,) float32


def _cast(scene, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hit distance (inf for none), primitive id and normal of each ray (origin, direction)."""
    import open3d as o3d

    result = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    return (
        result["t_hit"].numpy().astype(np.float64),
        result["primitive_ids"].numpy(),
        result["primitive_normals"].numpy(),
    )


class Lidar:
    def __init__(self, config: LidarConfig):
        self.config = config

    def azimuths_deg(self, phase: float) -> np.ndarray:
        """Azimuth of each column (columns,), counter-clockwise from x; `phase` in [0, 1) shifts them by a
        fraction of a step, as the spin is not synchronised to the scan."""
        return (np.arange(self.config.columns) + phase) * self.config.azimuth_step_deg

    def sweep_fraction(self, phase: float) -> np.ndarray:
        """Share of the scan period elapsed when each column fires (columns,), in [0, 1): clockwise from behind."""
        return sweep_fraction_at(self.azimuths_deg(phase))

    def directions(self, phase: float) -> np.ndarray:
        """Unit ray directions (beams * columns, 3) in the sensor frame, beam-major (see `azimuths_deg`)."""
        c = self.config
        elevation = np.radians(np.asarray(c.elevations_deg))[:, None]
        azimuth = np.radians(self.azimuths_deg(phase))[None, :]
        return np.stack(
            [
                np.cos(elevation) * np.cos(azimuth),
                np.cos(elevation) * np.sin(azimuth),
                np.sin(elevation) * np.ones_like(azimuth),
            ],
            -1,
        ).reshape(-1, 3)

    def column_poses(self, T_world_sensor: np.ndarray, T_world_sweep_end: np.ndarray, phase: float) -> np.ndarray:
        """T_world_sensor (columns, 4, 4) at each column's firing time during a sweep from T_world_sensor
        (the stamp) to T_world_sweep_end (one scan period later)."""
        return interpolate_transform(T_world_sensor, T_world_sweep_end, self.sweep_fraction(phase))

    def scan(
        self,
        world,
        T_world_sensor: np.ndarray,
        rng: np.random.Generator,
        T_world_sweep_end: np.ndarray | None = None,
        dynamic: DynamicScene | None = None,
    ) -> np.ndarray:
        """Points (N, 4) float32 (x, y, z, reflectance) in the sensor frame; swept from T_world_sensor to
        T_world_sweep_end when that is given (else one instant), with `dynamic` objects in the scene."""
        c = self.config
        phase = rng.random()
        directions = self.directions(phase)
        beam = np.arange(len(directions)) // c.columns
        lifts = self.beam_origins()[beam]  # (rays, 3) in the sensor frame
        if T_world_sweep_end is None:
            world_dirs = directions @ T_world_sensor[:3, :3].T
            origins = np.broadcast_to(T_world_sensor[:3, 3], directions.shape)
            if c.beam_heights_m is not None:
                origins = origins + lifts @ T_world_sensor[:3, :3].T
        else:
            poses = self.column_poses(T_world_sensor, T_world_sweep_end, phase)
            column = np.arange(len(directions)) % c.columns
            world_dirs = np.einsum("nij,nj->ni", poses[column, :3, :3], directions)
            origins = poses[column, :3, 3]
            if c.beam_heights_m is not None:
                origins = origins + np.einsum("nij,nj->ni", poses[column, :3, :3], lifts)
        scene = world.scene()
        distance = np.zeros(len(directions))
        hit_range = np.full(len(directions), np.inf)
        material = np.zeros(len(directions), dtype=np.uint8)
        base = np.zeros(len(directions), dtype=np.float32)
        normal = np.zeros((len(directions), 3))
        pending = np.arange(len(directions))
        for _ in range(3):  # first surface, then up to two pass-throughs (leaves, glass, fences)
            rays = np.hstack([origins[pending] + distance[pending, None] * world_dirs[pending], world_dirs[pending]])
            t, primitive, hit_normal = _cast(scene, rays)
            static = np.ones(len(pending), dtype=bool)  # the hit is on the world, not on a moving object
            if dynamic is not None:
                t_moving, primitive_moving, normal_moving = _cast(dynamic.scene, rays)
                static = ~(t_moving < t)
                t = np.where(static, t, t_moving)
                hit_normal = np.where(static[:, None], hit_normal, normal_moving)
            hit = np.isfinite(t) & (distance[pending] + t <= c.max_range)
            pending, t, static, primitive = pending[hit], t[hit], static[hit], primitive[hit]
            hit_range[pending] = distance[pending] + t
            normal[pending] = hit_normal[hit]
            material[pending[static]] = world.material[primitive[static]]
            base[pending[static]] = world.reflectance[primitive[static]]
            if dynamic is not None:
                on_object = primitive_moving[hit][~static]
                material[pending[~static]] = dynamic.material[on_object]
                base[pending[~static]] = dynamic.reflectance[on_object]
            # Moving objects are opaque: a ray that reaches one ends there.
            passes = rng.random(len(pending)) < np.where(static, _PASS_PROBABILITY[material[pending]], 0.0)
            hit_range[pending[passes]] = np.inf
            pending = pending[passes]
            distance[pending] += t[passes] + 0.05  # restart just behind the porous surface
            if len(pending) == 0:
                break
        keep = np.isfinite(hit_range) & (hit_range >= c.min_range)
        if c.ego_box is not None:
            keep &= ~self.blocked_by_ego(directions)
        r, n, dirs = hit_range[keep], normal[keep], directions[keep]
        cosine = np.abs(np.einsum("ij,ij->i", n, world_dirs[keep]))
        reflectance = base[keep].astype(np.float64)
        power = reflectance * np.maximum(cosine, 0.02) / r**2
        detected = (rng.random(len(r)) < 1 - np.exp(-power / c.detection_power)) & (rng.random(len(r)) >= c.dropout)
        noisy = r + rng.normal(0, 1, len(r)) * np.hypot(c.range_noise, _EXTRA_NOISE[material[keep]])
        if c.laser_range_bias:
            noisy = noisy + self.laser_biases()[beam[keep]]
        reflectance = np.clip(reflectance * (0.35 + 0.65 * cosine) + rng.normal(0, 0.02, len(r)), 0.0, 1.0)
        if c.intensity_gamma != 1.0 or c.intensity_floor:
            reflectance = reflectance**c.intensity_gamma
            reflectance[reflectance < c.intensity_floor] = 0.0
        xyz = dirs * noisy[:, None] if c.beam_heights_m is None else lifts[keep] + dirs * noisy[:, None]
        points = np.column_stack([xyz, reflectance])[detected]
        return points.astype(np.float32)

    def beam_origins(self) -> np.ndarray:
        """Origin of each beam (beams, 3) in the sensor frame: lifted by beam_heights_m, else the sensor origin."""
        heights = self.config.beam_heights_m or (0.0,) * self.config.beams
        return np.column_stack([np.zeros((len(heights), 2)), heights])

    def laser_biases(self) -> np.ndarray:
        """Constant range offset of each laser (beams,), m: fixed for a sensor model (its own RNG stream)."""
        return np.random.default_rng([self.config.beams, 5]).normal(
            0.0, self.config.laser_range_bias, self.config.beams
        )

    def blocked_by_ego(self, directions: np.ndarray) -> np.ndarray:
        """Rays (sensor frame) that reach the plane of the car's roof, ego_box's depth below the sensor, over the
        car's footprint: the car body hides what lies beyond (a real driver drops those returns)."""
        behind, ahead, half_width, depth = self.config.ego_box
        down = directions[:, 2] < 0
        travel = np.where(down, depth / np.maximum(-directions[:, 2], 1e-9), 0.0)
        x, y = directions[:, 0] * travel, directions[:, 1] * travel
        return down & (x > -behind) & (x < ahead) & (np.abs(y) < half_width)
