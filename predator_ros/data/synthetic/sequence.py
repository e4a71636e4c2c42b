"""Seed -> KITTI sequence: a world, a drive with revisits through it, and one LiDAR scan per pose,
written in the real KITTI odometry format (poses relative to the first scan, as in KITTI).

Options that widen what the data varies, all off by default (the default sequences stay byte-identical:
their randomness comes from new RNG streams): motion distortion (each scan swept over the scan period
while the car moves), moving cars and pedestrians, a clutter scale for the world, and the LiDAR's
mounting height and range noise (through `lidar_preset`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from predator_ros.data.kitti import write_sequence
from predator_ros.data.synthetic.lidar import Lidar, LidarConfig, lidar_preset
from predator_ros.data.synthetic.styles import StyleConfig, with_clutter
from predator_ros.data.synthetic.traffic import EgoDrive, Traffic, make_traffic
from predator_ros.data.synthetic.trajectory import (
    SCAN_PERIOD,
    collisions,
    count_revisit_events,
    find_revisits,
    plan_route,
    route_path,
    sample_poses,
)
from predator_ros.data.synthetic.world import World, build_world, style_config
from predator_ros.geometry.transforms import from_xyz_rpy, invert, make_transform

DRIVE_ATTEMPTS = 20  # routes drawn for a seed, at most (the first that qualifies is driven)

# velodyne -> camera-0: axes swap (x forward -> z forward, y left -> -x, z up -> -y), a few tenths of a
# degree of misalignment and the lever arm of the KITTI car (camera 0.27 m ahead of the LiDAR).
KITTI_TR = make_transform(np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]), None) @ from_xyz_rpy(
    0.27, 0.0, -0.08, 0.0072, -0.0081, 0.0004
)


@dataclass
class SyntheticDrive:
    world: World
    lidar: LidarConfig
    poses_world: np.ndarray  # (N, 4, 4) T_world_velodyne_i in the world (map) frame
    arc_length: np.ndarray  # (N,) metres driven at each scan
    times: np.ndarray  # (N,) seconds
    revisits: np.ndarray  # (M, 2) scan pairs near in space, far along the drive
    seed: int
    motion_distortion: bool = False  # sweep each scan from its pose to the next one's
    traffic: Traffic | None = None  # moving objects, placed at each scan's time
    clutter_scale: float = 1.0  # the world's clutter relative to its style's (recorded, applied when built)
    turning_radius: float | None = None  # U-turns around a circle of this radius (m); None: hairpins (route_path)

    @property
    def poses(self) -> np.ndarray:
        """T_scan0_velodyne_i: poses relative to the first scan, the convention of KITTI."""
        return invert(self.poses_world[0]) @ self.poses_world

    def sweep_end(self, i: int) -> np.ndarray:
        """T_world_velodyne one scan period after scan i: the next scan's pose; after the last scan its
        step from the one before repeated (no motion for a one-scan drive)."""
        P = self.poses_world
        if i + 1 < len(P):
            return P[i + 1]
        return P[i] @ invert(P[i - 1]) @ P[i] if len(P) > 1 else P[i]

    def scan(self, i: int) -> np.ndarray:
        """Scan i (N, 4) float32; deterministic per (seed, i), independent of the other scans."""
        return Lidar(self.lidar).scan(
            self.world,
            self.poses_world[i],
            np.random.default_rng([self.seed, 2, i]),
            self.sweep_end(i) if self.motion_distortion else None,
            self.traffic.scene_at(self.times[i], self.poses_world[i]) if self.traffic else None,
        )

    def settings(self) -> dict:
        """The generator options of this drive, as synthetic.yaml records them (`generator_settings`)."""
        return generator_settings(
            self.lidar,
            self.motion_distortion,
            len(self.traffic.objects) if self.traffic else 0,
            self.clutter_scale,
            self.turning_radius,
        )


def is_swept(directory: str | os.PathLike) -> bool:
    """Whether the generator swept the scans of this KITTI sequence directory over the scan period (its
    synthetic.yaml says motion_distortion); real KITTI scans are deskewed, and have no synthetic.yaml."""
    meta = Path(directory) / "synthetic.yaml"
    return meta.is_file() and bool((yaml.safe_load(meta.read_text()) or {}).get("motion_distortion", False))


def generator_settings(
    lidar: LidarConfig,
    motion_distortion: bool = False,
    dynamic_objects: int = 0,
    clutter_scale: float = 1.0,
    turning_radius: float | None = None,
) -> dict:
    """The options a sequence was generated with, by their synthetic.yaml keys; the defaults describe a
    sequence whose synthetic.yaml predates them (a turning radius is recorded only when there is one)."""
    turning = {} if turning_radius is None else {"turning_radius_m": float(turning_radius)}
    return {
        "lidar": lidar.name,
        "beams": lidar.beams,
        "sensor_height_m": float(lidar.sensor_height),
        "range_noise_m": float(lidar.range_noise),
        "motion_distortion": bool(motion_distortion),
        "dynamic_objects": int(dynamic_objects),
        "clutter_scale": float(clutter_scale),
    } | turning


def plan_drive(
    seed: int,
    num_scans: int,
    style: str | StyleConfig = "grid",
    lidar: str | int | LidarConfig = "hdl64",
    scan_spacing: float = 1.0,
    min_revisits: int = 0,
    world: World | None = None,
    *,
    motion_distortion: bool = False,
    dynamic_objects: int = 0,
    clutter_scale: float = 1.0,
    turning_radius: float | None = None,
) -> SyntheticDrive:
    """World and trajectory for a seed. With `min_revisits` > 0, revisits are scheduled early and
    often, and routes are redrawn until at least that many revisit events occur. With `turning_radius` (a drive as
    a car makes it) a route on which the car's body would pass through an object (a hedge beside a lane:
    `collisions`) is redrawn too; up to DRIVE_ATTEMPTS routes in all. (Without it, drives stay those of before.)
    `clutter_scale` multiplies the style's clutter (`styles.with_clutter`) when the world is built here;
    `dynamic_objects` moving cars and pedestrians share the roads with the drive; `turning_radius`: see route_path."""
    if num_scans < 1 or scan_spacing <= 0:
        raise ValueError(f"need num_scans >= 1 and scan_spacing > 0, got {num_scans}, {scan_spacing}")
    if dynamic_objects < 0:
        raise ValueError(f"dynamic_objects must be >= 0, got {dynamic_objects}")
    config = lidar if isinstance(lidar, LidarConfig) else lidar_preset(lidar)
    world = world or build_world(seed, with_clutter(style_config(style), clutter_scale))
    length = num_scans * scan_spacing
    revisit_every = (60.0, max(100.0, length / (min_revisits + 1))) if min_revisits else (250.0, 600.0)
    min_detour = 50.0 if min_revisits else 150.0
    car_like = turning_radius is not None  # U-turns, their speed and a path clear of objects as a car drives them
    for attempt in range(DRIVE_ATTEMPTS if min_revisits or car_like else 1):
        rng = np.random.default_rng([seed, 1, attempt])
        route = plan_route(
            rng, world.network, 1.6 * length + 300.0, revisit_every, min_detour, compact=min_revisits > 0
        )
        poses, arc = sample_poses(
            rng,
            world.terrain,
            route_path(world.network, route, turning_radius=turning_radius),
            num_scans,
            scan_spacing,
            config.sensor_height,
            strict_turns=car_like,
        )
        revisits = find_revisits(poses[:, :3, 3], arc)
        if count_revisit_events(revisits) >= min_revisits and not (
            car_like and len(collisions(world.scene(), poses, config.sensor_height))
        ):
            break
    else:
        raise RuntimeError(
            f"no drive of {num_scans} scans with {min_revisits} revisits"
            + (" and clear of the world's objects" if car_like else "")
            + f" found for seed {seed} in {DRIVE_ATTEMPTS} routes; use more scans, a larger --scan-spacing or another seed"
        )
    times = np.arange(num_scans) * SCAN_PERIOD + np.random.default_rng([seed, 3]).normal(0, 2e-4, num_scans)
    times -= times[0]
    times = np.maximum.accumulate(times)
    traffic = None
    if dynamic_objects:
        ego = EgoDrive(route, poses[:, :2, 3], times)
        traffic = make_traffic(seed, world, dynamic_objects, ego, times[-1] + SCAN_PERIOD)
    return SyntheticDrive(
        world,
        config,
        poses,
        arc,
        times,
        revisits,
        seed,
        motion_distortion,
        traffic,
        float(clutter_scale),
        turning_radius,
    )


def generate_sequence(
    root: str | os.PathLike,
    sequence: str = "00",
    seed: int = 0,
    num_scans: int = 200,
    style: str | StyleConfig = "grid",
    lidar: str | int | LidarConfig = "hdl64",
    scan_spacing: float = 1.0,
    min_revisits: int = 0,
    progress: bool = True,
    *,
    motion_distortion: bool = False,
    dynamic_objects: int = 0,
    clutter_scale: float = 1.0,
    turning_radius: float | None = None,
) -> SyntheticDrive:
    """Write a synthetic KITTI odometry sequence under root; returns the drive (world, poses, revisits).
    The options after `progress` are those of `plan_drive`.

    Besides the KITTI files, sequences/NN/synthetic.yaml records the generator settings (options
    included), the world pose of scan 0 and the revisit count, so the sequence can be traced back to its seed."""
    drive = plan_drive(
        seed,
        num_scans,
        style,
        lidar,
        scan_spacing,
        min_revisits,
        motion_distortion=motion_distortion,
        dynamic_objects=dynamic_objects,
        clutter_scale=clutter_scale,
        turning_radius=turning_radius,
    )
    directory = write_sequence(
        root, sequence, (drive.scan(i) for i in range(num_scans)), drive.poses, drive.times, KITTI_TR, progress=progress
    )
    meta = {
        "generator": "predator_ros.data.synthetic",
        "seed": int(seed),
        "style": drive.world.style,
        **drive.settings(),
        "scans": int(num_scans),
        "scan_spacing_m": float(scan_spacing),
        "drive_length_m": float(drive.arc_length[-1]),
        "revisit_events": count_revisit_events(drive.revisits),
        "T_world_scan0": drive.poses_world[0].tolist(),
    }
    (Path(directory) / "synthetic.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return drive
