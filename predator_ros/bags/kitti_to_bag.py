"""Convert a KITTI odometry sequence (real or synthetic) to a ROS 2 bag (mcap default, or sqlite3).

Topics (frames as in REP 105, KITTI's "world" being the velodyne frame of scan 0):
  /velodyne_points     sensor_msgs/PointCloud2  x, y, z, intensity float32, frame `velodyne`; plus `time` (s
                                                after the stamp, as Velodyne's driver) for a synthetic
                                                sequence swept with motion distortion (synthetic.yaml)
  /kitti/ground_truth  nav_msgs/Odometry        pose T_world_velodyne, frame `world`, child `velodyne`
  /tf                  tf2_msgs/TFMessage       world -> base_link per scan
  /tf_static           tf2_msgs/TFMessage       base_link -> velodyne (identity), velodyne -> camera_0
                                                (inverse of calib Tr), transient-local QoS
Stamps: --start-time plus times.txt, in integer nanoseconds. Sequences without poses (KITTI 11-21)
get the point clouds and the static transforms only.

Example:
  predator-ros kitti-to-bag /data/kitti 00 bags/kitti00 --last 499 --voxel 0.2
"""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rosbags.rosbag2 import StoragePlugin, Writer
from tqdm import tqdm

from predator_ros.bags.typestore import BAG_MESSAGES, kilted_typestore
from predator_ros.bags.writer import LATCHED_QOS
from predator_ros.data.kitti import KittiFormatError, KittiSequence
from predator_ros.data.synthetic.lidar import sweep_times
from predator_ros.data.synthetic.sequence import is_swept
from predator_ros.data.synthetic.trajectory import SCAN_PERIOD
from predator_ros.geometry.transforms import invert
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.messages.stamps import NANOSECONDS
from predator_ros.tool import chosen, tool

XYZI_FIELDS = ("x", "y", "z", "intensity")  # little-endian float32, point_step 16
XYZIT_FIELDS = (*XYZI_FIELDS, "time")

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


@dataclass(frozen=True)
class BagOptions:
    storage: str = "mcap"
    first: int = 0
    last: int | None = None  # inclusive; None = the last scan
    every: int = 1
    voxel: float = 0.0  # 0 keeps every point
    topic: str = "/velodyne_points"
    odometry_topic: str = "/kitti/ground_truth"
    lidar_frame: str = "velodyne"
    base_frame: str = "base_link"
    world_frame: str = "world"
    start_time_ns: int = 1_600_000_000 * NANOSECONDS
    progress: bool = True


def scan_indices(length: int, options: BagOptions) -> range:
    last = length - 1 if options.last is None else options.last
    if not 0 <= options.first <= last < length or options.every < 1:
        raise ValueError(
            f"scan range --first {options.first} --last {last} --every {options.every} "
            f"is not valid for a sequence of {length} scans (indices 0..{length - 1})"
        )
    return range(options.first, last + 1, options.every)


def partial_path(output: Path) -> Path:
    """Where the bag is written until it is complete (same name inside, so its files keep their names)."""
    return output.with_name(output.name + ".partial") / output.name


def write_bag(sequence: KittiSequence, output: Path, options: BagOptions) -> dict:
    """Write the bag into `output`, replacing it if it exists; returns message counts per topic.

    The bag is written under `<output>.partial` and renamed when complete, so an interrupted run
    never leaves something that looks like a finished bag, nor destroys an older bag.
    """
    indices = scan_indices(len(sequence), options)
    partial = partial_path(output)
    if partial.parent.exists():
        shutil.rmtree(partial.parent)
    partial.parent.mkdir(parents=True)
    typestore = kilted_typestore()
    counts = {}
    writer = Writer(partial, version=9, storage_plugin=STORAGES[options.storage])
    writer.open()

    def connect(topic, msgtype, **qos):
        counts[topic] = 0
        return writer.add_connection(topic, msgtype, typestore=typestore, **qos)

    def write(connection, stamp, msg):
        writer.write(connection, stamp, typestore.serialize_cdr(msg, msg.__msgtype__))
        counts[connection.topic] += 1

    swept = is_swept(sequence.directory)
    fields = XYZIT_FIELDS if swept else XYZI_FIELDS
    try:  # close (not abort) on errors too, so the scans written so far stay readable
        start = options.start_time_ns + int(round(sequence.times[indices[0]] * NANOSECONDS))
        clouds = connect(options.topic, "sensor_msgs/msg/PointCloud2")
        tf_static = connect(
            "/tf_static", "tf2_msgs/msg/TFMessage", offered_qos_profiles=[LATCHED_QOS]
        )  # as robot_state_publisher
        write(
            tf_static,
            start,
            BAG_MESSAGES.tf(
                [
                    BAG_MESSAGES.transform_stamped(np.eye(4), start, options.base_frame, options.lidar_frame),
                    BAG_MESSAGES.transform_stamped(invert(sequence.Tr), start, options.lidar_frame, "camera_0"),
                ]
            ),
        )
        if sequence.poses is not None:
            odometry = connect(options.odometry_topic, "nav_msgs/msg/Odometry")
            tf = connect("/tf", "tf2_msgs/msg/TFMessage")
        for i in tqdm(
            indices,
            desc=f"sequence {sequence.sequence} -> {output.name}",
            unit="scan",
            disable=None if options.progress else True,
        ):
            stamp = options.start_time_ns + int(round(sequence.times[i] * NANOSECONDS))
            points = sequence.scan(i)
            if options.voxel > 0:
                points = points[voxel_downsample(points[:, :3], options.voxel, return_index=True)[1]]
            if swept:
                points = np.column_stack([points, sweep_times(points, SCAN_PERIOD)])
            write(clouds, stamp, BAG_MESSAGES.pointcloud2(points, fields, stamp, options.lidar_frame))
            if sequence.poses is not None:
                T_world_lidar = sequence.poses[i]
                write(
                    odometry,
                    stamp,
                    BAG_MESSAGES.odometry(T_world_lidar, stamp, options.world_frame, options.lidar_frame),
                )
                write(
                    tf,
                    stamp,
                    BAG_MESSAGES.tf(
                        [BAG_MESSAGES.transform_stamped(T_world_lidar, stamp, options.world_frame, options.base_frame)]
                    ),
                )
    finally:
        writer.close()
    if output.exists():
        shutil.rmtree(output)
    partial.rename(output)
    partial.parent.rmdir()
    return counts


def bag_size_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def command(
    root: Annotated[Path, typer.Argument(help="KITTI odometry root (holds sequences/ and poses/)")],
    sequence_name: Annotated[str, typer.Argument(metavar="SEQUENCE", help="sequence name, e.g. 00")],
    output: Annotated[Path, typer.Argument(help="bag folder to create")],
    storage: Annotated[str, typer.Option(help=f"of {', '.join(sorted(STORAGES))}")] = "mcap",
    first: Annotated[int, typer.Option(help="first scan index")] = 0,
    last: Annotated[int | None, typer.Option(help="last scan index, inclusive (default: last scan)")] = None,
    every: Annotated[int, typer.Option(help="keep every k-th scan")] = 1,
    voxel: Annotated[float, typer.Option(help="voxel size in m to downsample each scan (0: keep all points)")] = 0.0,
    topic: Annotated[str, typer.Option(help="PointCloud2 topic")] = "/velodyne_points",
    odometry_topic: Annotated[str, typer.Option(help="ground-truth Odometry topic")] = "/kitti/ground_truth",
    start_time: Annotated[float, typer.Option(help="epoch seconds of times.txt's zero")] = 1_600_000_000.0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace an existing output bag")] = False,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress bar")] = False,
) -> int:
    chosen([storage], sorted(STORAGES), "--storage")
    if voxel < 0 or start_time < 0:
        raise typer.BadParameter("--voxel and --start-time must not be negative")
    options = BagOptions(
        storage=storage,
        first=first,
        last=last,
        every=every,
        voxel=voxel,
        topic=topic,
        odometry_topic=odometry_topic,
        start_time_ns=int(round(start_time * 1e6)) * 1000,
        progress=not no_progress,
    )
    if output.exists() and not overwrite:
        print(f"error: {output} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    try:
        sequence = KittiSequence(root, sequence_name)
        counts = write_bag(sequence, output, options)
    except (KittiFormatError, ValueError) as error:
        kept = f" (the scans written so far are in {partial_path(output)})" if partial_path(output).exists() else ""
        print(f"error: {error}{kept}", file=sys.stderr)
        return 2
    if sequence.poses is None:
        print("note: the sequence has no poses file; wrote point clouds and static transforms only")
    summary = ", ".join(f"{topic}: {n}" for topic, n in counts.items())
    print(f"wrote {output} ({options.storage}, {bag_size_bytes(output) / 1e6:.1f} MB): {summary}")
    return 0


main = tool(command)
