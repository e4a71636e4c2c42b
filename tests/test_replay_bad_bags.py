"""Bags the replay cannot (fully) use: a one-line error, a non-zero exit, and what was replayed before
the fault still in --out. Every bag here is a real rosbags file."""

from __future__ import annotations

import dataclasses
import gc
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from replay_fixtures import straight_drive, write_bag
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from predator_ros.bags.recovery import complete_records_end
from predator_ros.bags.typestore import BAG_MESSAGES, kilted_typestore
from predator_ros.messages.decode import pointcloud2_to_array
from predator_ros.replay.command import EXIT_BAD_BAG, EXIT_USAGE, main

REPO = Path(__file__).resolve().parents[1]


def replay(bag: Path, out: Path, *args) -> int:
    return main([str(bag), "--out", str(out), "--method", "icp", "--no-progress", "--no-plots", *args])


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("replay_bag: error: ")
    return err[0]


def output_topics(out: Path) -> dict[str, int]:
    with AnyReader([out / "replay"], default_typestore=kilted_typestore()) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


@pytest.fixture(autouse=True)
def _no_garbage_of_earlier_tests(capsys):
    # rclpy prints "exception was never retrieved" when an earlier test's futures are collected; collected here, that
    # goes to a capture nobody reads, not into the one-line error these tests check.
    gc.collect()
    capsys.readouterr()


@pytest.fixture(scope="module")
def good_messages():
    return list(straight_drive(10))


def test_clouds_with_point_times_are_replayed_as_they_are_with_a_note(tmp_path, capsys):
    """Deskewing is off by default; the replay says which time field it left unused, and uses it when told."""
    timed = []
    for topic, msgtype, stamp, msg in straight_drive(6):
        if topic == "/velodyne_points":
            xyz = pointcloud2_to_array(msg)
            msg = BAG_MESSAGES.pointcloud2(
                np.column_stack([xyz, np.linspace(0.0, 0.099, len(xyz))]), ("x", "y", "z", "t"), stamp, "velodyne"
            )
        timed.append((topic, msgtype, stamp, msg))
    bag = write_bag(tmp_path / "timed", timed)
    assert replay(bag, tmp_path / "plain") == 0
    assert "field 't'), used as they are" in capsys.readouterr().out
    assert summary(tmp_path / "plain")["input"]["unused_time_field"] == "t"
    assert "deskewed" not in summary(tmp_path / "plain")["counts"]
    assert replay(bag, tmp_path / "deskewed", "--set", "scan.time_field=auto") == 0
    assert "used as they are" not in capsys.readouterr().out
    assert summary(tmp_path / "deskewed")["input"]["unused_time_field"] is None
    assert summary(tmp_path / "deskewed")["counts"]["deskewed"] > 0


def test_a_missing_bag_is_one_line_and_exit_3_from_the_installed_command(tmp_path):
    result = subprocess.run(
        ["predator-ros", "replay", str(tmp_path / "nope"), "--out", str(tmp_path / "out"), "--method", "icp"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == EXIT_BAD_BAG
    assert result.stderr.strip() == f"replay_bag: error: bag {tmp_path / 'nope'} does not exist"
    assert summary(tmp_path / "out")["status"] == {
        "ok": False,
        "complete": False,
        "error": f"bag {tmp_path / 'nope'} does not exist",
    }


def test_an_empty_bag(tmp_path, capsys):
    bag = write_bag(tmp_path / "empty", [])
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    assert "is empty: it has no messages" in error_line(capsys)


def test_a_bag_without_point_clouds_names_what_it_has(tmp_path, capsys, good_messages):
    bag = write_bag(tmp_path / "odom_only", [m for m in good_messages if m[0] != "/velodyne_points"])
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    line = error_line(capsys)
    assert "no sensor_msgs/msg/PointCloud2 topic" in line and "/kitti/ground_truth (nav_msgs/msg/Odometry)" in line


def test_a_topic_that_is_not_in_the_bag(tmp_path, capsys, good_messages):
    bag = write_bag(tmp_path / "good", good_messages)
    assert replay(bag, tmp_path / "out", "--topic", "/os1/points") == EXIT_BAD_BAG
    assert "point cloud topic /os1/points is not in the bag" in error_line(capsys)


def test_an_unknown_message_type_on_the_cloud_topic_is_refused_and_elsewhere_ignored(tmp_path, capsys, good_messages):
    typestore = get_typestore(Stores.ROS2_KILTED)
    typestore.register(get_types_from_msg("uint8[] payload\nstring vendor", "acme_msgs/msg/Blob"))
    blob = typestore.types["acme_msgs/msg/Blob"](payload=np.arange(8, dtype=np.uint8), vendor="acme")
    stamp = good_messages[0][2]
    bag = write_bag(tmp_path / "blob", [("/lidar/blob", "acme_msgs/msg/Blob", stamp, blob)], typestore=typestore)
    assert replay(bag, tmp_path / "out1", "--topic", "/lidar/blob") == EXIT_BAD_BAG
    assert "topic /lidar/blob has type acme_msgs/msg/Blob, expected sensor_msgs/msg/PointCloud2" in error_line(capsys)
    # The same unknown type next to usable topics is simply not read.
    mixed = write_bag(
        tmp_path / "mixed", [("/lidar/blob", "acme_msgs/msg/Blob", stamp, blob), *good_messages], typestore=typestore
    )
    assert replay(mixed, tmp_path / "out2") == 0
    assert summary(tmp_path / "out2")["counts"]["scans_read"] == 10


def test_a_message_that_cannot_be_decoded_stops_the_replay_after_what_came_before(tmp_path, capsys, good_messages):
    messages = list(good_messages)
    topic, msgtype, stamp, _ = messages[12]  # the 7th cloud
    assert topic == "/velodyne_points"
    messages[12] = (topic, msgtype, stamp, b"\x00\x01\x00\x00 definitely not a PointCloud2")
    bag = write_bag(tmp_path / "corrupt", messages, storage="sqlite3")
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    assert "cannot decode message 6 of /velodyne_points (sensor_msgs/msg/PointCloud2)" in error_line(capsys)
    result = summary(tmp_path / "out")
    assert result["status"]["complete"] is False and result["counts"]["scans_read"] == 6
    assert result["counts"]["keyframes"] >= 2
    assert output_topics(tmp_path / "out")["/tf"] == 6  # one map -> odom per replayed scan


def test_a_truncated_mcap_is_replayed_up_to_its_last_complete_record(tmp_path, capsys):
    bag = write_bag(tmp_path / "cut", straight_drive(30, points=8000))  # 3.8 MB of clouds, 2.7 MB cut: chunks of 1 MB
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: int(mcap.stat().st_size * 0.7)])
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    line = error_line(capsys)
    assert "is truncated (recording interrupted?): replayed its first 2.3 of 2.7 MB" in line
    assert "the 0.4 MB after it are unreadable" in line
    result = summary(tmp_path / "out")
    assert 0 < result["counts"]["scans_read"] < 30 and result["status"]["ok"] is False
    assert output_topics(tmp_path / "out")["/tf"] == result["counts"]["scans_read"]
    # Cut 10 bytes after a complete record, the sizes round alike: the bytes lost say it is not whole.
    whole = mcap.read_bytes()
    mcap.write_bytes(whole[: complete_records_end(whole) + 10])
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    assert "replayed its first 2.3 of 2.3 MB, up to the last complete record; the 10 bytes" in error_line(capsys)
    # Cut inside the first chunk, nothing is complete: still the truncation, not "empty".
    mcap.write_bytes(mcap.read_bytes()[:100_000])
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    assert error_line(capsys).endswith("and no message is complete before the cut")


def test_a_bag_directory_without_metadata_is_replayed_in_full(tmp_path, capsys, good_messages):
    bag = write_bag(tmp_path / "copied", good_messages)
    (bag / "metadata.yaml").unlink()  # only the .mcap was copied: a normal case, not a truncation
    assert replay(bag, tmp_path / "out") == 0
    assert capsys.readouterr().err == ""
    result = summary(tmp_path / "out")
    assert result["status"]["ok"] is True and result["counts"]["scans_read"] == 10
    # Without metadata and cut: still read up to the cut, and reported.
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: int(mcap.stat().st_size * 0.7)])
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    assert "is truncated (recording interrupted?)" in error_line(capsys)


def test_a_file_that_is_no_bag(tmp_path, capsys):
    bag = tmp_path / "notes.mcap"
    bag.write_text("these are my notes, not a bag\n")
    assert replay(bag, tmp_path / "out") == EXIT_BAD_BAG
    assert "cannot open" in error_line(capsys)


def test_malformed_clouds_are_skipped_and_counted_like_the_node_does(tmp_path, capsys, good_messages):
    messages = list(good_messages)
    topic, msgtype, stamp, cloud = messages[4]
    # The header says 12-byte points, the data still holds 16-byte ones.
    messages[4] = (topic, msgtype, stamp, dataclasses.replace(cloud, point_step=12, row_step=12 * cloud.width))
    bag = write_bag(tmp_path / "bad_step", messages)
    assert replay(bag, tmp_path / "out") == 0
    counts = summary(tmp_path / "out")["counts"]
    assert counts["scans_read"] == 10 and counts["scans"] == 9
    assert counts["clouds_skipped"] == {"PointCloud2 data is too long": 1}


def test_clouds_without_the_named_fields_leave_nothing_to_replay(tmp_path, capsys, good_messages):
    bag = write_bag(tmp_path / "good", good_messages)
    assert replay(bag, tmp_path / "out", "--fields", "px,py,pz") == EXIT_BAD_BAG
    assert "no usable point clouds: all 10 were skipped (PointCloud2 has no field 'px')" in error_line(capsys)


def test_missing_predator_weights_is_a_usage_error(tmp_path, capsys, good_messages):
    bag = write_bag(tmp_path / "good", good_messages)
    code = main(
        [
            str(bag),
            "--out",
            str(tmp_path / "out"),
            "--method",
            "predator",
            "--weights",
            str(tmp_path / "none.pt"),
            "--no-progress",
        ]
    )
    assert code == EXIT_USAGE
    assert "PREDATOR weights not found" in error_line(capsys)


def test_configuration_errors_are_usage_errors_and_the_node_file_is_understood(tmp_path, capsys, good_messages):
    bag = write_bag(tmp_path / "good", good_messages)
    assert replay(bag, tmp_path / "out", "--set", "loop.nope=1") == EXIT_USAGE
    assert "unknown key loop.nope" in error_line(capsys)
    assert replay(bag, tmp_path / "out", "--set", "loop.search_radius=-3") == EXIT_USAGE
    assert "loop.search_radius: -3.0 is outside" in error_line(capsys)
    assert (
        replay(
            bag, tmp_path / "out", "--config", str(REPO / "config" / "registrar.yaml"), "--set", "keyframe.distance=2.5"
        )
        == 0
    )
    config = summary(tmp_path / "out")["config"]
    assert config["keyframe"]["distance"] == 2.5 and config["loop"]["min_time_gap"] == 2.0  # as in the file
