"""Time the synthetic generator: world build per style, per-scan generation per LiDAR preset (ray casting,
sensor model and writing the .bin file), and per scan with the widening options on (motion distortion,
moving objects), printed as Markdown tables.

Example (the command behind the numbers in docs/DATA.md):
    predator-ros benchmark synthetic --scans 30
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.benchmarks.results import Report
from predator_ros.data.kitti import write_velodyne_bin
from predator_ros.data.synthetic import LIDAR_PRESETS, STYLES, build_world, plan_drive
from predator_ros.tool import given_argv, tool


def time_scans(drive) -> tuple[int, float]:
    """Mean points and seconds per scan of the drive's scans, each written as a .bin file (after a warm-up)."""
    drive.scan(0)
    with tempfile.TemporaryDirectory() as tmp:
        start, points = time.perf_counter(), 0
        for i in range(len(drive.poses_world)):
            scan = drive.scan(i)
            write_velodyne_bin(Path(tmp) / f"{i:06d}.bin", scan)
            points += len(scan)
    return points // len(drive.poses_world), (time.perf_counter() - start) / len(drive.poses_world)


def command(
    scans: Annotated[int, typer.Option(help="scans timed per preset")] = 30,
    seed: Annotated[int, typer.Option()] = 0,
    dynamic_objects: Annotated[int, typer.Option(help="moving objects in the options table")] = 15,
) -> int:
    print(Report("benchmark synthetic", given_argv()).header() + "\n")
    print("| style | world build (s) | triangles |\n|---|---|---|")
    worlds = {}
    for style in sorted(STYLES):
        start = time.perf_counter()
        worlds[style] = build_world(seed, style)
        worlds[style].scene()
        print(f"| {style} | {time.perf_counter() - start:.1f} | {len(worlds[style].triangles) / 1e6:.2f} M |")
    print("\n| preset | beams x columns | points/scan | s/scan |\n|---|---|---|---|")
    for name, config in LIDAR_PRESETS.items():
        points, elapsed = time_scans(plan_drive(seed, scans, "grid", name, world=worlds["grid"]))
        print(f"| {name} | {config.beams} x {config.columns} | {points} | {elapsed:.3f} |")
    print("\n| hdl64, grid world | points/scan | s/scan |\n|---|---|---|")
    for label, options in (
        ("options off", {}),
        ("motion distortion", {"motion_distortion": True}),
        (f"{dynamic_objects} moving objects", {"dynamic_objects": dynamic_objects}),
        ("both", {"motion_distortion": True, "dynamic_objects": dynamic_objects}),
    ):
        points, elapsed = time_scans(plan_drive(seed, scans, "grid", "hdl64", world=worlds["grid"], **options))
        print(f"| {label} | {points} | {elapsed:.3f} |")
    return 0


main = tool(command)
