"""ROS message <-> numpy conversions: round trips, foreign cloud layouts, and every malformed input."""

from __future__ import annotations

import array

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Transform
from sensor_msgs.msg import PointCloud2, PointField

from predator_ros.geometry.transforms import from_xyz_rpy, random_yaw_transform
from predator_ros.messages.decode import (
    ConversionError,
    pointcloud2_to_array,
    pose_to_matrix,
    scan_arrays,
    transform_to_matrix,
)
from predator_ros.messages.stamps import time_to_seconds
from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_pose, matrix_to_transform, seconds_to_time

_NUMPY_TO_POINTFIELD = {
    "i1": PointField.INT8,
    "u1": PointField.UINT8,
    "i2": PointField.INT16,
    "u2": PointField.UINT16,
    "i4": PointField.INT32,
    "u4": PointField.UINT32,
    "f4": PointField.FLOAT32,
    "f8": PointField.FLOAT64,
}


def foreign_cloud(records: np.ndarray, height: int = 1, row_padding: int = 0) -> PointCloud2:
    """A PointCloud2 laid out exactly like a structured array (offsets, padding, byte order), the
    way a driver other than ours would publish it."""
    dtype = records.dtype
    big_endian = dtype[0].byteorder == ">"
    msg = PointCloud2(
        height=height, width=records.size // height, is_bigendian=big_endian, point_step=dtype.itemsize, is_dense=False
    )
    msg.fields = [
        PointField(
            name=name,
            offset=dtype.fields[name][1],
            count=1,
            datatype=_NUMPY_TO_POINTFIELD[dtype.fields[name][0].str[1:]],
        )
        for name in dtype.names
    ]
    rows = records.reshape(height, -1).view(np.uint8).reshape(height, -1)
    rows = np.concatenate([rows, np.full((height, row_padding), 0xAB, np.uint8)], axis=1)
    msg.row_step = rows.shape[1]
    msg.data = array.array("B", rows.tobytes())
    return msg


def ouster_like_records(n: int, rng: np.random.Generator, byte_order: str = "<", xyz_type: str = "f4") -> np.ndarray:
    """x, y, z with padding between them and after, plus intensity, ring and time fields."""
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "ring", "time"],
            "formats": [byte_order + xyz_type] * 3 + [byte_order + "f4", byte_order + "u2", byte_order + "u4"],
            "offsets": [0, 8, 16, 24, 28, 32],
            "itemsize": 48,
        }
    )
    records = np.zeros(n, dtype=dtype)
    for name in ("x", "y", "z"):
        records[name] = rng.uniform(-50, 50, n)
    records["intensity"] = rng.uniform(0, 255, n)
    records["ring"] = rng.integers(0, 128, n)
    records["time"] = rng.integers(0, 100_000, n)
    return records


def xyz_of(records: np.ndarray) -> np.ndarray:
    return np.stack([records[name].astype(np.float64) for name in ("x", "y", "z")], axis=1)


# --- PointCloud2 round trips and foreign layouts -------------------------------------------------


def test_xyz_round_trip_keeps_points_frame_and_stamp():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(1000, 3)) * 20
    msg = array_to_pointcloud2(points, frame_id="velodyne", stamp=Time(sec=12, nanosec=5))
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 1000, 12, 12000)
    assert msg.header.frame_id == "velodyne" and msg.header.stamp == Time(sec=12, nanosec=5)
    assert msg.is_dense
    decoded = pointcloud2_to_array(msg)
    assert decoded.dtype == np.float64 and decoded.shape == (1000, 3)
    np.testing.assert_array_equal(decoded, points.astype(np.float32))


def test_extra_columns_are_named_fields_and_can_be_read_in_any_order():
    points = np.arange(20, dtype=np.float64).reshape(5, 4)
    msg = array_to_pointcloud2(points, field_names=("x", "y", "z", "intensity"))
    assert [f.name for f in msg.fields] == ["x", "y", "z", "intensity"]
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in msg.fields)
    np.testing.assert_array_equal(pointcloud2_to_array(msg, ("intensity", "x")), points[:, [3, 0]])
    assert pointcloud2_to_array(msg, dtype=np.float32).dtype == np.float32


@pytest.mark.parametrize("byte_order", ["<", ">"])
@pytest.mark.parametrize("xyz_type", ["f4", "f8"])
def test_foreign_layouts_with_padding_extra_fields_and_either_byte_order(byte_order, xyz_type):
    records = ouster_like_records(500, np.random.default_rng(1), byte_order, xyz_type)
    msg = foreign_cloud(records)
    assert msg.is_bigendian == (byte_order == ">")
    np.testing.assert_array_equal(pointcloud2_to_array(msg), xyz_of(records))
    np.testing.assert_array_equal(pointcloud2_to_array(msg, ("ring", "time"))[:, 0], records["ring"])
    np.testing.assert_array_equal(pointcloud2_to_array(msg, ("time",))[:, 0], records["time"])


def test_organised_cloud_with_row_padding_drops_only_nonfinite_points():
    rng = np.random.default_rng(2)
    records = ouster_like_records(16 * 64, rng)
    records["x"][::7] = np.nan  # missing returns, as organised drivers publish them
    records["z"][3] = np.inf
    msg = foreign_cloud(records, height=16, row_padding=24)
    assert msg.row_step == 64 * 48 + 24
    finite = np.isfinite(xyz_of(records)).all(axis=1)
    np.testing.assert_array_equal(pointcloud2_to_array(msg), xyz_of(records)[finite])
    kept = pointcloud2_to_array(msg, drop_nonfinite=False)
    assert kept.shape == (16 * 64, 3) and np.isnan(kept[0, 0])


def _timed_cloud(name: str, kind: str, times) -> tuple[PointCloud2, np.ndarray]:
    dtype = np.dtype({"names": ["x", "y", "z", name], "formats": ["<f4"] * 3 + ["<" + kind], "itemsize": 24})
    records = np.zeros(len(times), dtype=dtype)
    for axis in ("x", "y", "z"):
        records[axis] = np.random.default_rng(4).uniform(-30, 30, len(times))
    records[name] = times
    return foreign_cloud(records), records


STAMP = 1_700_000_000.25


@pytest.mark.parametrize(
    "name, kind, raw, seconds",
    [
        ("t", "u4", [0, 50_000_000, 99_000_000], [0.0, 0.05, 0.099]),  # Ouster: ns since the sweep start
        ("time", "f4", [-0.1, -0.05, 0.0], [-0.1, -0.05, 0.0]),  # Velodyne: s from the stamp, here at the end
        ("timestamp", "f8", [STAMP, STAMP + 0.04, STAMP + 0.08], [0.0, 0.04, 0.08]),  # Hesai: absolute s
        ("offset_time", "u4", [0, 1_000_000, 2_000_000], [0.0, 0.001, 0.002]),  # Livox: ns
    ],
)
def test_point_times_of_common_drivers_come_as_seconds_from_the_stamp(name, kind, raw, seconds):
    msg, records = _timed_cloud(name, kind, raw)
    points, times = scan_arrays(msg, STAMP, "auto")
    np.testing.assert_array_equal(points, xyz_of(records))
    np.testing.assert_allclose(times, seconds, atol=1e-6)
    np.testing.assert_allclose(scan_arrays(msg, STAMP, name)[1], seconds, atol=1e-6)
    assert scan_arrays(msg, STAMP)[1] is None  # the default: no deskewing


def test_point_times_follow_their_points_and_a_missing_named_field_is_an_error():
    msg, records = _timed_cloud("t", "u4", [0, 10, 20, 30])
    records["x"][1] = np.nan
    points, times = scan_arrays(foreign_cloud(records), STAMP, "auto")
    assert len(points) == 3 and np.allclose(times, [0.0, 20e-9, 30e-9])
    assert scan_arrays(array_to_pointcloud2(np.ones((4, 3))), STAMP, "auto")[1] is None  # no time field: no times
    with pytest.raises(ConversionError, match="no field 'stamp_ns'"):
        scan_arrays(msg, STAMP, "stamp_ns")


def test_empty_cloud_decodes_to_empty_array():
    msg = array_to_pointcloud2(np.empty((0, 3)))
    assert pointcloud2_to_array(msg).shape == (0, 3)


def test_decoder_reads_rosbags_messages_from_the_same_bytes():
    """Offline replay hands over rosbags messages; they decode like rclpy ones."""
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore

    records = ouster_like_records(300, np.random.default_rng(3))
    typestore = get_typestore(Stores.ROS2_KILTED)
    bag_msg = typestore.deserialize_cdr(serialize_message(foreign_cloud(records)), "sensor_msgs/msg/PointCloud2")
    assert isinstance(bag_msg.data, np.ndarray)
    np.testing.assert_array_equal(pointcloud2_to_array(bag_msg), xyz_of(records))


# --- malformed clouds ---------------------------------------------------------------------------


def _valid_cloud() -> PointCloud2:
    return foreign_cloud(ouster_like_records(10, np.random.default_rng(4)))


def test_missing_field_names_the_field_and_what_exists():
    msg = _valid_cloud()
    msg.fields = [f for f in msg.fields if f.name != "z"]
    with pytest.raises(ConversionError, match=r"no field 'z'.*'intensity'.*'ring'"):
        pointcloud2_to_array(msg)


@pytest.mark.parametrize(
    "point_step, message", [(0, "point_step must be positive"), (18, "ends at byte 20 but point_step is 18")]
)
def test_wrong_point_step(point_step, message):
    msg = _valid_cloud()
    msg.point_step = point_step
    with pytest.raises(ConversionError, match=message):
        pointcloud2_to_array(msg)


def test_row_step_smaller_than_a_row():
    msg = _valid_cloud()
    msg.row_step -= 1
    with pytest.raises(ConversionError, match="row_step 479 is smaller than width"):
        pointcloud2_to_array(msg)


@pytest.mark.parametrize("change, word", [(-1, "truncated"), (+48, "too long")])
def test_data_size_must_match_the_header(change, word):
    msg = _valid_cloud()
    msg.data = array.array("B", bytes(len(msg.data) + change))
    with pytest.raises(ConversionError, match=f"data is {word}: {480 + change} bytes, expected"):
        pointcloud2_to_array(msg)


def test_truncated_by_a_wrong_width():
    msg = _valid_cloud()
    msg.width, msg.row_step = 11, 11 * 48
    with pytest.raises(ConversionError, match="truncated"):
        pointcloud2_to_array(msg)


def test_unknown_datatype_and_array_fields_are_refused():
    msg = _valid_cloud()
    msg.fields[1].datatype = 42
    with pytest.raises(ConversionError, match="field 'y' has unknown PointField datatype 42"):
        pointcloud2_to_array(msg)
    msg = _valid_cloud()
    msg.fields[0].count = 3
    with pytest.raises(ConversionError, match="field 'x' has count 3"):
        pointcloud2_to_array(msg)


@pytest.mark.parametrize(
    "points, names, message",
    [
        (np.zeros((4, 2)), None, r"shape \(N, 3\)"),
        (np.zeros(3), None, r"shape \(N, 3\)"),
        (np.zeros((4, 4)), ("x", "y", "z"), r"shape \(N, 3\)"),
        (np.zeros((4, 2)), ("x", "x"), "unique"),
    ],
)
def test_encoder_refuses_mismatched_arrays(points, names, message):
    with pytest.raises(ConversionError, match=message):
        array_to_pointcloud2(points, field_names=names)


def test_encoder_marks_nonfinite_clouds_not_dense():
    assert not array_to_pointcloud2(np.array([[0.0, np.nan, 1.0]])).is_dense


# --- transforms, poses and time -----------------------------------------------------------------


def test_transform_and_pose_round_trips():
    rng = np.random.default_rng(5)
    for _ in range(20):
        T = random_yaw_transform(rng, max_tilt=0.3, max_translation=100.0)
        T[2, 3] = rng.uniform(-5, 5)
        msg = matrix_to_transform(T)
        assert isinstance(msg, Transform)
        np.testing.assert_allclose(transform_to_matrix(msg), T, atol=1e-12)
        pose = matrix_to_pose(T)
        assert isinstance(pose, Pose)
        np.testing.assert_allclose(pose_to_matrix(pose), T, atol=1e-12)


def test_quaternion_is_normalised_on_the_way_in():
    msg = matrix_to_transform(from_xyz_rpy(1, 2, 3, 0.1, 0.2, 0.3))
    expected = transform_to_matrix(msg)
    for axis in "xyzw":
        setattr(msg.rotation, axis, getattr(msg.rotation, axis) * 3.0)
    np.testing.assert_allclose(transform_to_matrix(msg), expected, atol=1e-12)


def test_invalid_messages_raise():
    msg = Transform()
    msg.rotation.w = 0.0
    with pytest.raises(ConversionError, match="invalid rotation"):
        transform_to_matrix(msg)
    pose = Pose()
    pose.position.x = float("nan")
    with pytest.raises(ConversionError, match="invalid rotation .* or translation"):
        pose_to_matrix(pose)


@pytest.mark.parametrize(
    "T, message",
    [
        (np.eye(3), "4x4"),
        (np.full((4, 4), np.nan), "finite 4x4"),
        (np.diag([2.0, 2.0, 2.0, 1.0]), "not a rigid transform"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "not a rigid transform"),  # a reflection
        (np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]), "not a rigid transform"),
    ],
)
def test_non_rigid_matrices_are_refused(T, message):
    for convert in (matrix_to_transform, matrix_to_pose):
        with pytest.raises(ConversionError, match=message):
            convert(T)


def test_time_conversions():
    assert seconds_to_time(1.5) == Time(sec=1, nanosec=500_000_000)
    assert seconds_to_time(2.9999999999) == Time(sec=3, nanosec=0)  # rounding carries into sec
    assert time_to_seconds(Time(sec=7, nanosec=250_000_000)) == 7.25
    stamp = Time(sec=1_700_000_000, nanosec=123_456_789)
    back = seconds_to_time(time_to_seconds(stamp))
    assert back.sec == stamp.sec and abs(back.nanosec - stamp.nanosec) < 1000  # float64: sub-us at epoch scale
    for bad in (-0.1, float("nan"), float("inf"), 2.0**31):
        with pytest.raises(ConversionError, match="time must be in"):
            seconds_to_time(bad)
