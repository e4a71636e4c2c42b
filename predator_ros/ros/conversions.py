"""ROS 2 messages <-> numpy: PointCloud2 <-> arrays, Transform/Pose <-> 4x4 matrices, Time <-> seconds.

The readers (pointcloud2_to_array, transform_to_matrix, pose_to_matrix, time_to_seconds) only read
message attributes, so they take rosbags messages as well as rclpy ones; the writers build rclpy
messages. Bad input raises ConversionError, a ValueError whose text says what is wrong.
"""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Transform
from sensor_msgs.msg import PointCloud2, PointField

from predator_ros.geometry.transforms import from_quaternion_translation, to_quaternion_translation


class ConversionError(ValueError):
    """A message (or array) that cannot be converted: the text says what is wrong and with what."""


# PointField.datatype codes -> numpy scalar kinds (byte order is added from is_bigendian).
_FIELD_KINDS = {
    PointField.INT8: "i1", PointField.UINT8: "u1",
    PointField.INT16: "i2", PointField.UINT16: "u2",
    PointField.INT32: "i4", PointField.UINT32: "u4",
    PointField.FLOAT32: "f4", PointField.FLOAT64: "f8",
}


def array_to_pointcloud2(points: np.ndarray, frame_id: str = "", stamp: Time | None = None,
                         field_names: tuple[str, ...] | None = None) -> PointCloud2:
    """Unorganised PointCloud2 with one float32 field per column of an (N, k) array.

    field_names defaults to ("x", "y", "z") and must be given when k != 3, e.g. ("x", "y", "z", "intensity").
    """
    points = np.asarray(points)
    field_names = ("x", "y", "z") if field_names is None else tuple(field_names)
    if points.ndim != 2 or points.shape[1] != len(field_names):
        raise ConversionError(f"points must have shape (N, {len(field_names)}) for fields {field_names}, "
                              f"got {points.shape}")
    if len(set(field_names)) != len(field_names):
        raise ConversionError(f"field names must be unique, got {field_names}")
    values = np.ascontiguousarray(points, dtype="<f4")
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.height, msg.width = 1, values.shape[0]
    msg.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, name in enumerate(field_names)]
    msg.is_bigendian = False
    msg.point_step = 4 * len(field_names)
    msg.row_step = msg.point_step * msg.width
    msg.is_dense = bool(np.isfinite(values).all())
    msg.data = array.array("B", values.tobytes())  # array.array skips the per-byte checks of the setter
    return msg


def pointcloud2_to_array(msg, field_names: tuple[str, ...] = ("x", "y", "z"), dtype=np.float64,
                         drop_nonfinite: bool = True) -> np.ndarray:
    """Decode the named fields of any PointCloud2 layout into an (M, len(field_names)) array.

    Handles padding, extra fields, organised clouds (row padding too), every PointField type and
    both byte orders. With drop_nonfinite, rows with a NaN/inf in any requested field are dropped
    (organised clouds mark missing returns that way), so M <= width * height.
    Raises ConversionError for a missing or duplicate field, an impossible point_step/row_step or wrong data size.
    """
    layout = _field_layout(msg, field_names)
    n_points = msg.width * msg.height
    if n_points == 0:
        return np.empty((0, len(field_names)), dtype=dtype)
    rows = _rows_without_padding(msg)
    records = np.frombuffer(rows, dtype=layout, count=n_points)
    values = np.stack([records[name] for name in field_names], axis=1).astype(dtype, copy=False)
    if drop_nonfinite:
        values = values[np.isfinite(values).all(axis=1)]
    return values


def _field_layout(msg, field_names: tuple[str, ...]) -> np.dtype:
    """Structured dtype with the requested fields at their offsets, itemsize point_step."""
    if msg.point_step <= 0:
        raise ConversionError(f"point_step must be positive, got {msg.point_step}")
    names = [field.name for field in msg.fields]
    if len(set(names)) != len(names):  # which of two 'x' fields is meant is anyone's guess
        raise ConversionError(f"PointCloud2 has duplicate field names: {names}")
    available = {field.name: field for field in msg.fields}
    byte_order = ">" if msg.is_bigendian else "<"
    formats = []
    for name in field_names:
        field = available.get(name)
        if field is None:
            raise ConversionError(f"PointCloud2 has no field '{name}'; it has {sorted(available)}")
        kind = _FIELD_KINDS.get(field.datatype)
        if kind is None:
            raise ConversionError(f"field '{name}' has unknown PointField datatype {field.datatype}")
        if field.count != 1:
            raise ConversionError(f"field '{name}' has count {field.count}; only scalar fields are read")
        end = field.offset + int(kind[1])
        if end > msg.point_step:
            raise ConversionError(f"field '{name}' ends at byte {end} but point_step is {msg.point_step}")
        formats.append(byte_order + kind)
    return np.dtype({"names": list(field_names), "formats": formats,
                     "offsets": [available[name].offset for name in field_names],
                     "itemsize": msg.point_step})


def _rows_without_padding(msg) -> memoryview | np.ndarray:
    """The point bytes of all rows, back to back, after checking their size against the header."""
    packed_row = msg.width * msg.point_step
    if msg.row_step < packed_row:
        raise ConversionError(f"row_step {msg.row_step} is smaller than width * point_step = "
                              f"{msg.width} * {msg.point_step} = {packed_row}")
    data = memoryview(msg.data).cast("B")
    expected = msg.height * msg.row_step
    if len(data) != expected:
        problem = "truncated" if len(data) < expected else "too long"
        raise ConversionError(f"PointCloud2 data is {problem}: {len(data)} bytes, expected height * row_step = "
                              f"{msg.height} * {msg.row_step} = {expected}")
    if msg.row_step == packed_row:
        return data
    rows = np.frombuffer(data, dtype=np.uint8).reshape(msg.height, msg.row_step)
    return np.ascontiguousarray(rows[:, :packed_row])


def _read_rigid(rotation, translation) -> np.ndarray:
    """4x4 matrix from quaternion and vector message parts (Transform and Pose share them)."""
    try:
        return from_quaternion_translation([rotation.x, rotation.y, rotation.z, rotation.w],
                                           [translation.x, translation.y, translation.z])
    except ValueError as error:
        raise ConversionError(str(error)) from None


def _write_rigid(T: np.ndarray, rotation, translation) -> None:
    """Fill quaternion and vector message parts from a 4x4 matrix, after checking it is rigid."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ConversionError(f"expected a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
            and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0])):
        raise ConversionError(f"matrix is not a rigid transform:\n{T}")
    quaternion, offset = to_quaternion_translation(T)
    rotation.x, rotation.y, rotation.z, rotation.w = quaternion.tolist()
    translation.x, translation.y, translation.z = offset.tolist()


def transform_to_matrix(msg: Transform) -> np.ndarray:
    """4x4 float64 matrix of a geometry_msgs/Transform (the quaternion is normalised)."""
    return _read_rigid(msg.rotation, msg.translation)


def matrix_to_transform(T: np.ndarray) -> Transform:
    """geometry_msgs/Transform of a 4x4 rigid transform."""
    msg = Transform()
    _write_rigid(T, msg.rotation, msg.translation)
    return msg


def pose_to_matrix(msg: Pose) -> np.ndarray:
    """4x4 float64 matrix of a geometry_msgs/Pose (the quaternion is normalised)."""
    return _read_rigid(msg.orientation, msg.position)


def matrix_to_pose(T: np.ndarray) -> Pose:
    """geometry_msgs/Pose of a 4x4 rigid transform."""
    msg = Pose()
    _write_rigid(T, msg.orientation, msg.position)
    return msg


def time_to_seconds(msg: Time) -> float:
    """Seconds since the epoch of a builtin_interfaces/Time."""
    return msg.sec + msg.nanosec * 1e-9


MAX_TIME = 2.0**31 - 1.0  # s: the last whole second a builtin_interfaces/Time holds (int32 seconds)


def output_time(seconds: float) -> Time:
    """seconds_to_time for the stamps of outputs, clamped to [0, MAX_TIME] (NaN: 0), so that no stamp an
    input carried can make publishing fail (the node also refuses such inputs on arrival)."""
    return seconds_to_time(min(seconds, MAX_TIME) if seconds >= 0.0 else 0.0)


def seconds_to_time(seconds: float) -> Time:
    """builtin_interfaces/Time of a non-negative time in seconds, rounded to the nanosecond."""
    if not math.isfinite(seconds) or seconds < 0 or seconds >= 2**31:
        raise ConversionError(f"time must be in [0, 2^31) s, got {seconds}")
    sec = math.floor(seconds)
    nanosec = round((seconds - sec) * 1e9)
    if nanosec == 1_000_000_000:
        sec, nanosec = sec + 1, 0
    return Time(sec=int(sec), nanosec=int(nanosec))

