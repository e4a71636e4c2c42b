"""Make the second session of the sample data: the sample drive's area driven the other way round, from
another start, as its own small rosbag2 (bags/sample_drive_reverse).

The world and the first drive are regenerated from the sample bag's settings (make_sample_bag's defaults:
seed 3, 450 scans, grid, 32 beams). The second drive follows the first drive's path backwards from scan
--from down to scan --to, shifted --lane-shift metres to the right (the lane of the other direction), at
the same 10 Hz / 1 m pace; every --every-th scan goes into the bag, voxel-downsampled like the first.

Its /kitti/ground_truth is in the first bag's world frame (the velodyne frame of sample_drive's first
scan), so the true T_map_odom of a replay with --prior-map is its first ground-truth pose; stamps start
--start-offset seconds after the first bag's.

  python -m predator_ros.bags.make_second_session --out bags/sample_drive_reverse
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.bags.kitti_to_bag import BagOptions, bag_size_bytes, write_bag
from predator_ros.data.kitti import KittiSequence, write_sequence
from predator_ros.data.synthetic import KITTI_TR, Lidar, plan_drive
from predator_ros.data.synthetic.roads import polyline_frames, resample_polyline
from predator_ros.data.synthetic.trajectory import SCAN_PERIOD, sample_poses
from predator_ros.geometry.transforms import invert, yaw_of
from predator_ros.tool import tool

SAMPLE = {"seed": 3, "num_scans": 450, "style": "grid", "lidar": 32, "min_revisits": 2}  # make_sample_bag's
SAMPLE_EVERY = 3  # the first bag keeps every 3rd scan


def reversed_drive(drive, first: int, last: int, lane_shift: float, seed: int) -> np.ndarray:
    """Poses T_world_velodyne (N, 4, 4) along the first drive's path from scan `first` back to `last`,
    `lane_shift` m to the right of the new direction, 1 m apart at 10 Hz."""
    path = resample_polyline(drive.poses_world[first : last - 1 : -1, :2, 3], 0.25)
    _, _, left = polyline_frames(path)
    path = resample_polyline(path - lane_shift * left, 0.25)
    length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    rng = np.random.default_rng([seed, 7])
    poses, _ = sample_poses(rng, drive.world.terrain, path, int(length * 0.75), 1.0, drive.lidar.sensor_height)
    return poses


def summary(out: Path, counts: dict, poses: np.ndarray, first_poses: np.ndarray) -> str:
    """Per message: the nearest message of the first bag, its distance and the heading change."""
    lines = [f"bag: {out} ({bag_size_bytes(out) / 1e6:.1f} MB)", "", "| topic | messages |", "|---|---|"]
    lines += [f"| {topic} | {n} |" for topic, n in counts.items()]
    lines += ["", "| message | nearest sample_drive message | distance m | heading change deg |", "|---|---|---|---|"]
    for k, T in enumerate(poses):
        distance = np.linalg.norm(first_poses[:, :2, 3] - T[:2, 3], axis=1)
        near = int(distance.argmin())
        turn = abs(np.degrees(np.angle(np.exp(1j * (yaw_of(T) - yaw_of(first_poses[near]))))))
        lines.append(f"| {k} | {near} | {distance[near]:.1f} | {turn:.0f} |")
    T0 = poses[0]
    lines.append(
        f"\ntrue T_map_odom (first ground-truth pose): {T0[:3, 3].round(2).tolist()} m, "
        f"yaw {np.degrees(yaw_of(T0)):.1f} deg"
    )
    return "\n".join(lines)


def command(
    out: Annotated[Path, typer.Option(help="bag folder to write")] = Path("bags/sample_drive_reverse"),
    first: Annotated[int, typer.Option("--from", help="first drive's scan to start at")] = 265,
    last: Annotated[int, typer.Option("--to", help="first drive's scan to drive back to")] = 100,
    lane_shift: Annotated[float, typer.Option(help="to the right of the new direction (m)")] = 3.5,
    every: Annotated[int, typer.Option(help="keep every k-th generated scan in the bag")] = 5,
    voxel: Annotated[float, typer.Option(help="voxel downsampling of the bag's clouds (m)")] = 0.4,
    start_offset: Annotated[float, typer.Option(help="seconds after the first bag's start")] = 600.0,
    overwrite: Annotated[bool, typer.Option("--overwrite")] = False,
) -> int:
    if out.exists() and not overwrite:
        print(f"error: {out} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    drive = plan_drive(
        SAMPLE["seed"], SAMPLE["num_scans"], SAMPLE["style"], SAMPLE["lidar"], min_revisits=SAMPLE["min_revisits"]
    )
    T_world_map = drive.poses_world[0]  # the first bag's world: its first scan
    poses_world = reversed_drive(drive, first, last, lane_shift, SAMPLE["seed"])
    kept = np.arange(0, len(poses_world), every)
    lidar = Lidar(drive.lidar)
    scans = (lidar.scan(drive.world, poses_world[i], np.random.default_rng([SAMPLE["seed"], 8, int(i)])) for i in kept)
    poses = invert(T_world_map) @ poses_world[kept]
    with tempfile.TemporaryDirectory() as tmp:
        write_sequence(tmp, "00", scans, poses, kept * SCAN_PERIOD, KITTI_TR)
        options = BagOptions(voxel=voxel, start_time_ns=BagOptions.start_time_ns + int(start_offset * 1e9))
        counts = write_bag(KittiSequence(tmp, "00"), out, options)
    print(summary(out, counts, poses, drive.poses[::SAMPLE_EVERY]))
    return 0


main = tool(command)


if __name__ == "__main__":
    sys.exit(main())
