"""KITTI sequence -> rosbag2 (mcap and sqlite3) round trip through real rosbags files."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability

from predator_ros.bags import kitti_to_bag
from predator_ros.bags.typestore import kilted_typestore
from predator_ros.data.kitti import KittiSequence, write_sequence
from predator_ros.data.pair_io import load_pairs
from predator_ros.data.synthetic.lidar import sweep_times
from predator_ros.data.synthetic.trajectory import SCAN_PERIOD
from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.messages.decode import pointcloud2_to_array, pose_to_matrix, scan_arrays, transform_to_matrix
from predator_ros.messages.stamps import stamp_nanoseconds, time_to_seconds


def xyzi(cloud) -> np.ndarray:
    return pointcloud2_to_array(cloud, ("x", "y", "z", "intensity"), np.float32, drop_nonfinite=False)


REPO = Path(__file__).resolve().parents[1]
START_NS = 1_700_000_000_123_456_789
# KITTI's real velodyne -> camera-0 calibration has this rotation (up to round-off).
TR = from_xyz_rpy(-0.0119, -0.0540, -0.2921, -np.pi / 2, 0.0, -np.pi / 2)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    rng = np.random.default_rng(7)
    n = 6
    scans = [
        np.column_stack([rng.uniform(-50, 50, (m, 3)), rng.uniform(0, 1, m)]).astype(np.float32)
        for m in rng.integers(800, 1500, n)
    ]
    poses = np.stack([from_xyz_rpy(3.1 * i, 0.7 * i, 0.05 * i, 0.01 * i, -0.02 * i, 0.4 * i) for i in range(n)])
    times = np.cumsum(rng.uniform(0.09, 0.11, n)) - 0.1
    root = tmp_path_factory.mktemp("kitti")
    write_sequence(root, "04", scans, poses, times, TR)
    return KittiSequence(root, "04")


def _read(bag):
    messages = {}
    with AnyReader([bag], default_typestore=kilted_typestore()) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append((timestamp, msg))
    return messages, qos


def _convert(sequence, out, *args):
    start = f"{START_NS / 1e9:.9f}"
    return kitti_to_bag.main(
        [str(sequence.root), sequence.sequence, str(out), "--start-time", start, "--no-progress", *args]
    )


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_reads_back_identical_points_and_poses(sequence, tmp_path, storage):
    assert _convert(sequence, tmp_path / "bag", "--storage", storage) == 0
    assert next((tmp_path / "bag").glob("*.mcap" if storage == "mcap" else "*.db3"))
    messages, qos = _read(tmp_path / "bag")
    clouds, odometry, tf = messages["/velodyne_points"], messages["/kitti/ground_truth"], messages["/tf"]
    assert len(clouds) == len(odometry) == len(tf) == len(sequence)
    # --start-time is given to the microsecond by the CLI: compare stamps at that resolution.
    start_us = round(START_NS / 1000) * 1000
    for i, ((t_cloud, cloud), (t_odom, odom), (_, tf_msg)) in enumerate(zip(clouds, odometry, tf)):
        expected_ns = start_us + round(sequence.times[i] * 1e9)
        assert (
            t_cloud
            == t_odom
            == stamp_nanoseconds(cloud.header.stamp)
            == stamp_nanoseconds(odom.header.stamp)
            == expected_ns
        )
        assert cloud.header.frame_id == "velodyne"
        assert [f.name for f in cloud.fields] == ["x", "y", "z", "intensity"]
        np.testing.assert_array_equal(xyzi(cloud), sequence.scan(i))
        assert (odom.header.frame_id, odom.child_frame_id) == ("world", "velodyne")
        np.testing.assert_allclose(pose_to_matrix(odom.pose.pose), sequence.poses[i], atol=1e-12)
        (world_base,) = tf_msg.transforms
        assert (world_base.header.frame_id, world_base.child_frame_id) == ("world", "base_link")
        np.testing.assert_allclose(transform_to_matrix(world_base.transform), sequence.poses[i], atol=1e-12)
    ((_, static),) = messages["/tf_static"]
    frames = {(t.header.frame_id, t.child_frame_id): transform_to_matrix(t.transform) for t in static.transforms}
    np.testing.assert_allclose(frames[("base_link", "velodyne")], np.eye(4), atol=1e-15)
    np.testing.assert_allclose(frames[("velodyne", "camera_0")], invert(sequence.Tr), atol=1e-9)
    assert qos["/tf_static"][0].durability == QosDurability.TRANSIENT_LOCAL
    assert not (tmp_path / "bag.partial").exists()


def test_a_swept_synthetic_sequence_gets_the_point_times_the_node_deskews_with(sequence, tmp_path):
    swept = tmp_path / "kitti"
    shutil.copytree(sequence.root, swept)
    (swept / "sequences" / "04" / "synthetic.yaml").write_text("generator: test\nmotion_distortion: true\n")
    assert _convert(KittiSequence(swept, "04"), tmp_path / "bag", "--last", "1") == 0
    messages, _ = _read(tmp_path / "bag")
    for i, (_, cloud) in enumerate(messages["/velodyne_points"]):
        assert [f.name for f in cloud.fields] == ["x", "y", "z", "intensity", "time"]
        points, times = scan_arrays(cloud, time_to_seconds(cloud.header.stamp), "auto")
        np.testing.assert_array_equal(points, sequence.scan(i)[:, :3])
        np.testing.assert_allclose(times, sweep_times(sequence.scan(i), SCAN_PERIOD), atol=1e-7)
        assert 0.0 <= times.min() and times.max() < SCAN_PERIOD


def test_range_subsampling_and_voxel_options(sequence, tmp_path):
    assert (
        _convert(
            sequence,
            tmp_path / "sub",
            "--first",
            "1",
            "--last",
            "4",
            "--every",
            "2",
            "--voxel",
            "10",
            "--topic",
            "/points",
        )
        == 0
    )
    messages, _ = _read(tmp_path / "sub")
    clouds = messages["/points"]
    assert len(clouds) == 2 and len(messages["/kitti/ground_truth"]) == 2
    for (stamp, cloud), i in zip(clouds, (1, 3)):
        assert stamp == round(START_NS / 1000) * 1000 + round(sequence.times[i] * 1e9)
        points, original = xyzi(cloud), sequence.scan(i)
        assert 0 < len(points) < len(original)
        keys = np.floor(points[:, :3] / 10).astype(int)
        assert len(np.unique(keys, axis=0)) == len(points)  # one point per 10 m voxel
        original_rows = {row.tobytes() for row in original}
        assert all(row.tobytes() in original_rows for row in points)  # kept points are real returns


def test_cli_errors_keep_existing_data(sequence, tmp_path, capsys):
    out = tmp_path / "bag"
    assert _convert(sequence, out) == 0
    before = sorted(p.name for p in out.iterdir())
    assert _convert(sequence, out) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert _convert(sequence, out, "--overwrite", "--last", "99") == 2
    assert "not valid for a sequence of 6 scans" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before
    assert len(_read(out)[0]["/velodyne_points"]) == 6


def test_truncated_scan_fails_cleanly_and_keeps_the_old_bag(sequence, tmp_path, capsys):
    root = tmp_path / "copy"
    scans = [sequence.scan(i) for i in range(len(sequence))]
    write_sequence(root, "04", scans, sequence.poses, sequence.times, sequence.Tr)
    copy = KittiSequence(root, "04")
    out = tmp_path / "bag"
    assert _convert(copy, out) == 0
    bin_path = copy.scan_paths[3]
    bin_path.write_bytes(bin_path.read_bytes()[:-6])
    assert _convert(copy, out, "--overwrite") == 2
    err = capsys.readouterr().err
    assert "truncated" in err and "bag.partial" in err
    assert len(_read(out)[0]["/velodyne_points"]) == 6  # the earlier bag is untouched
    assert len(_read(tmp_path / "bag.partial" / "bag")[0]["/velodyne_points"]) == 3


def test_sequence_without_poses_gets_clouds_only(sequence, tmp_path):
    root = tmp_path / "noposes"
    write_sequence(
        root, "11", [sequence.scan(0), sequence.scan(1)], sequence.poses[:2], sequence.times[:2], sequence.Tr
    )
    (root / "poses" / "11.txt").unlink()
    assert kitti_to_bag.main([str(root), "11", str(tmp_path / "bag"), "--no-progress"]) == 0
    messages, _ = _read(tmp_path / "bag")
    assert set(messages) == {"/velodyne_points", "/tf_static"}


def test_the_installed_command_runs_without_a_terminal(sequence, tmp_path):
    result = subprocess.run(
        ["predator-ros", "kitti-to-bag", str(sequence.root), "04", str(tmp_path / "bag")],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "wrote" in result.stdout and "/velodyne_points: 6" in result.stdout
    assert "Traceback" not in result.stderr


def test_sample_bag_matches_its_loop_list():
    """bags/sample_drive: small, complete, and its _loops.csv indexes the bag's own messages."""
    bag, loops = REPO / "bags" / "sample_drive", REPO / "bags" / "sample_drive_loops.csv"
    assert kitti_to_bag.bag_size_bytes(bag) <= 25e6
    messages, _ = _read(bag)
    clouds, odometry = messages["/velodyne_points"], messages["/kitti/ground_truth"]
    assert len(clouds) == len(odometry) == len(messages["/tf"]) >= 150
    assert all(len(xyzi(cloud)) > 1000 for _, cloud in clouds)
    poses = np.stack([pose_to_matrix(odom.pose.pose) for _, odom in odometry])
    pairs = load_pairs(loops)
    assert {p.bucket for p in pairs} & {"10-30", "30-60"}
    for p in pairs:
        assert p.kind == "loop" and p.source > p.target and p.overlap >= 0.1
        np.testing.assert_allclose(p.T_target_source, invert(poses[p.target]) @ poses[p.source], atol=1e-6)
