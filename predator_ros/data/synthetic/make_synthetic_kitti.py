"""Write a synthetic LiDAR sequence in KITTI odometry format (velodyne/*.bin, calib.txt, times.txt,
poses/NN.txt), readable by predator_ros.data.kitti.KittiSequence.

Example:
    predator-ros make-synthetic-kitti --seed 7 --scans 500 --out /tmp/synth --style suburb
    predator-ros make-synthetic-kitti --seed 7 --scans 500 --out /tmp/synth --lidar os128 --sensor-height 2.0 \
        --motion-distortion --dynamic-objects 10 --clutter-scale 1.5
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated, Literal

import typer

from predator_ros.data.synthetic import LIDAR_PRESETS, STYLES, count_revisit_events, generate_sequence, lidar_preset
from predator_ros.tool import chosen, tool


def command(
    seed: Annotated[int, typer.Option(help="world and drive seed (same seed: identical files)")],
    scans: Annotated[int, typer.Option(help="number of scans (10 Hz)")],
    out: Annotated[Path, typer.Option(help="dataset root (gets sequences/NN and poses/NN.txt)")],
    sequence: Annotated[str, typer.Option(help="sequence name, e.g. 00")] = "00",
    style: Annotated[str, typer.Option(help=f"layout style, of {', '.join(sorted(STYLES))}")] = "grid",
    beams: Annotated[Literal[64, 32, 16, 128, 40], typer.Option(help="LiDAR preset by beams")] = 64,
    lidar: Annotated[
        str | None,
        typer.Option(help=f"LiDAR preset by name (instead of --beams), of {', '.join(sorted(LIDAR_PRESETS))}"),
    ] = None,
    sensor_height: Annotated[
        float | None, typer.Option(help="LiDAR height above the ground (m; default the preset's)")
    ] = None,
    range_noise: Annotated[float | None, typer.Option(help="range noise, 1 sigma (m; default the preset's)")] = None,
    motion_distortion: Annotated[
        bool, typer.Option("--motion-distortion", help="sweep each scan over 0.1 s while driving (not deskewed)")
    ] = False,
    dynamic_objects: Annotated[int, typer.Option(help="moving cars and pedestrians")] = 0,
    clutter_scale: Annotated[float, typer.Option(help="furniture, trees, parked cars x the style's")] = 1.0,
    scan_spacing: Annotated[
        float, typer.Option(help="mean metres between scans, i.e. speed x 0.1 s (1.0 = 36 km/h)")
    ] = 1.0,
    revisits: Annotated[
        int, typer.Option(help="guarantee at least this many revisit events (compact drive with early revisits)")
    ] = 0,
    turning_radius: Annotated[
        float | None,
        typer.Option(
            help="U-turns around a turning circle of this radius (m), as a car makes them (e.g. 6); default: a "
            "hairpin within the road's width, as in the training and test sequences"
        ),
    ] = None,
) -> int:
    chosen([style], sorted(STYLES), "--style")
    chosen([lidar] if lidar else [], sorted(LIDAR_PRESETS), "--lidar")
    if scans < 1 or scan_spacing <= 0:
        raise typer.BadParameter("--scans must be >= 1 and --scan-spacing > 0")
    if dynamic_objects < 0 or clutter_scale < 0:
        raise typer.BadParameter("--dynamic-objects and --clutter-scale must be >= 0")
    if turning_radius is not None and turning_radius <= 0:
        raise typer.BadParameter("--turning-radius must be > 0")
    start = time.perf_counter()
    try:
        drive = generate_sequence(
            out,
            sequence,
            seed,
            scans,
            style,
            lidar_preset(lidar or beams, sensor_height, range_noise),
            scan_spacing,
            revisits,
            progress=True,
            motion_distortion=motion_distortion,
            dynamic_objects=dynamic_objects,
            clutter_scale=clutter_scale,
            turning_radius=turning_radius,
        )
    except (RuntimeError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    elapsed = time.perf_counter() - start
    print(
        f"wrote {scans} scans to {out}/sequences/{sequence} ({drive.arc_length[-1]:.0f} m driven, "
        f"{count_revisit_events(drive.revisits)} revisit events, {len(drive.world.triangles)} triangles, "
        f"{elapsed:.1f} s = {elapsed / scans:.3f} s/scan incl. world)"
    )
    return 0


main = tool(command)
