"""Small real bags for the replay tests, built once per test session (cached by argument).

revisit_bag(): a 16-beam KITTI-format drive through a small synthetic town that comes back past its
start in the opposite direction (the node tests' drive: seed 5, 125 scans 1 m apart, scans 106-124
revisit 0-14), every 3rd scan kept, written with write_sequence and converted by kitti_to_bag.py
with 0.3 m voxels: 42 clouds of about 3-4k points, /kitti/ground_truth, /tf, /tf_static.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from dataclasses import replace
from functools import cache, lru_cache
from pathlib import Path

import numpy as np

from predator_ros.bags import kitti_to_bag

EVERY = 3
# The replay settings the drive needs: it is 12 s long and revisits its start after about 100 m.
LOOP_SETTINGS = ["--set", "loop.min_time_gap=5.0"]


def _workdir() -> Path:
    root = Path(tempfile.mkdtemp(prefix="replay_tests_"))
    atexit.register(shutil.rmtree, root, True)
    return root


@lru_cache(maxsize=1)
def _root() -> Path:
    return _workdir()


@lru_cache(maxsize=1)
def kitti_sequence() -> Path:
    """KITTI root holding sequence 00 (every EVERY-th scan of the drive)."""
    from predator_ros.data.kitti import write_sequence
    from predator_ros.data.synthetic import KITTI_TR, STYLES, plan_drive

    drive = plan_drive(
        5, 125, replace(STYLES["grid"], cells=(2, 2), block=(60.0, 75.0)), 16, scan_spacing=1.0, min_revisits=1
    )
    keep = np.arange(0, 125, EVERY)
    root = _root() / "kitti"
    poses = np.asarray(drive.poses)[keep]
    write_sequence(root, "00", (drive.scan(int(i)) for i in keep), invert_first(poses), drive.times[keep], KITTI_TR)
    return root


def invert_first(poses: np.ndarray) -> np.ndarray:
    """Poses relative to the first (KITTI's world is the velodyne frame of scan 0)."""
    from predator_ros.geometry.transforms import invert

    return np.stack([invert(poses[0]) @ T for T in poses])


@cache
def revisit_bag(storage: str = "mcap") -> Path:
    out = _root() / f"revisit_{storage}"
    code = kitti_to_bag.main(
        [str(kitti_sequence()), "00", str(out), "--voxel", "0.3", "--storage", storage, "--no-progress"]
    )
    assert code == 0
    return out


# ---- hand-made bags ------------------------------------------------------------------------------------


def write_bag(path: Path, messages, storage: str = "mcap", typestore=None) -> Path:
    """A rosbag2 of (topic, msgtype, stamp_ns, message or raw CDR bytes) in the given order."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from predator_ros.bags.typestore import kilted_typestore

    typestore = typestore or kilted_typestore()
    writer = Writer(
        path, version=9, storage_plugin={"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    )
    writer.open()
    connections = {}
    for topic, msgtype, stamp, msg in messages:
        if topic not in connections:
            connections[topic] = writer.add_connection(topic, msgtype, typestore=typestore)
        data = msg if isinstance(msg, bytes) else typestore.serialize_cdr(msg, msgtype)
        writer.write(connections[topic], stamp, data)
    writer.close()
    return path


def straight_drive(count: int = 10, points: int = 1500, seed: int = 0):
    """(topic, msgtype, stamp_ns, message) of `count` random clouds 1 m apart with ground truth."""
    from predator_ros.bags.typestore import BAG_MESSAGES
    from predator_ros.geometry.transforms import make_transform

    rng = np.random.default_rng(seed)
    start = 1_600_000_000 * 10**9
    for i in range(count):
        stamp = start + i * 100_000_000
        xyzi = np.column_stack(
            [rng.uniform(-30, 30, (points, 2)), rng.uniform(-2, 5, points), rng.uniform(0, 1, points)]
        )
        yield (
            "/velodyne_points",
            "sensor_msgs/msg/PointCloud2",
            stamp,
            BAG_MESSAGES.pointcloud2(xyzi, ("x", "y", "z", "intensity"), stamp, "velodyne"),
        )
        pose = make_transform(None, [float(i), 0.0, 0.0])
        yield (
            "/kitti/ground_truth",
            "nav_msgs/msg/Odometry",
            stamp,
            BAG_MESSAGES.odometry(pose, stamp, "world", "velodyne"),
        )
