"""Time the synthetic generator: world build per style and per-scan generation per LiDAR preset
(ray casting, sensor model and writing the .bin file), printed as a Markdown table.

Example (the command behind the numbers in docs/DATA.md):
    predator-ros benchmark synthetic --scans 30
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from predator_ros.data.kitti import write_velodyne_bin
from predator_ros.data.synthetic import LIDAR_PRESETS, STYLES, build_world, plan_drive


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=30, help="scans timed per preset")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}\n"
    )
    print("| style | world build (s) | triangles |\n|---|---|---|")
    worlds = {}
    for style in sorted(STYLES):
        start = time.perf_counter()
        worlds[style] = build_world(args.seed, style)
        worlds[style].scene()
        print(f"| {style} | {time.perf_counter() - start:.1f} | {len(worlds[style].triangles) / 1e6:.2f} M |")
    print("\n| preset | beams x columns | points/scan | s/scan |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name, config in LIDAR_PRESETS.items():
            drive = plan_drive(args.seed, args.scans, "grid", name, world=worlds["grid"])
            drive.scan(0)  # warm-up
            start, points = time.perf_counter(), 0
            for i in range(args.scans):
                scan = drive.scan(i)
                write_velodyne_bin(Path(tmp) / f"{i:06d}.bin", scan)
                points += len(scan)
            elapsed = (time.perf_counter() - start) / args.scans
            print(f"| {name} | {config.beams} x {config.columns} | {points // args.scans} | {elapsed:.3f} |")
    return 0
