"""Write a synthetic LiDAR sequence in KITTI odometry format (velodyne/*.bin, calib.txt, times.txt,
poses/NN.txt), readable by predator_ros.data.kitti.KittiSequence.

Example:
    predator-ros make-synthetic-kitti --seed 7 --scans 500 --out /tmp/synth --style suburb
    predator-ros make-synthetic-kitti --seed 7 --scans 500 --out /tmp/synth --lidar os128 --sensor-height 2.0 \
        --motion-distortion --dynamic-objects 10 --clutter-scale 1.5
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from predator_ros.data.synthetic import LIDAR_PRESETS, STYLES, count_revisit_events, generate_sequence, lidar_preset


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, required=True, help="world and drive seed (same seed: identical files)")
    parser.add_argument("--scans", type=int, required=True, help="number of scans (10 Hz)")
    parser.add_argument("--out", type=Path, required=True, help="dataset root (gets sequences/NN and poses/NN.txt)")
    parser.add_argument("--sequence", default="00", help="sequence name, e.g. 00 (default 00)")
    parser.add_argument("--style", default="grid", choices=sorted(STYLES), help="layout style (default grid)")
    parser.add_argument(
        "--beams", type=int, default=64, choices=[64, 32, 16, 128, 40], help="LiDAR preset by beams (default 64)"
    )
    parser.add_argument("--lidar", choices=sorted(LIDAR_PRESETS), help="LiDAR preset by name (instead of --beams)")
    parser.add_argument("--sensor-height", type=float, help="LiDAR height above the ground (m; default the preset's)")
    parser.add_argument("--range-noise", type=float, help="range noise, 1 sigma (m; default the preset's)")
    parser.add_argument(
        "--motion-distortion", action="store_true", help="sweep each scan over 0.1 s while driving (not deskewed)"
    )
    parser.add_argument("--dynamic-objects", type=int, default=0, help="moving cars and pedestrians (default 0)")
    parser.add_argument(
        "--clutter-scale", type=float, default=1.0, help="furniture, trees, parked cars x the style's (default 1)"
    )
    parser.add_argument(
        "--scan-spacing",
        type=float,
        default=1.0,
        help="mean metres between scans, i.e. speed x 0.1 s (default 1.0 = 36 km/h)",
    )
    parser.add_argument(
        "--revisits",
        type=int,
        default=0,
        help="guarantee at least this many revisit events (compact drive with early revisits)",
    )
    args = parser.parse_args(argv)
    if args.scans < 1 or args.scan_spacing <= 0:
        parser.error("--scans must be >= 1 and --scan-spacing > 0")
    if args.dynamic_objects < 0 or args.clutter_scale < 0:
        parser.error("--dynamic-objects and --clutter-scale must be >= 0")
    start = time.perf_counter()
    try:
        drive = generate_sequence(
            args.out,
            args.sequence,
            args.seed,
            args.scans,
            args.style,
            lidar_preset(args.lidar or args.beams, args.sensor_height, args.range_noise),
            args.scan_spacing,
            args.revisits,
            progress=True,
            motion_distortion=args.motion_distortion,
            dynamic_objects=args.dynamic_objects,
            clutter_scale=args.clutter_scale,
        )
    except (RuntimeError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    elapsed = time.perf_counter() - start
    print(
        f"wrote {args.scans} scans to {args.out}/sequences/{args.sequence} ({drive.arc_length[-1]:.0f} m driven, "
        f"{count_revisit_events(drive.revisits)} revisit events, {len(drive.world.triangles)} triangles, "
        f"{elapsed:.1f} s = {elapsed / args.scans:.3f} s/scan incl. world)"
    )
    return 0
