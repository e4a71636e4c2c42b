"""Messages -> numpy: PointCloud2 -> arrays, Transform/Pose -> 4x4 matrices.

The decoders only read message attributes, so they take rclpy messages and rosbags messages alike.
Bad input raises ConversionError, a ValueError whose text says what is wrong.
"""

from __future__ import annotations

import numpy as np

from predator_ros.geometry.transforms import from_quaternion_translation


class ConversionError(ValueError):
    """A message (or array) that cannot be converted: the text says what is wrong and with what."""


# sensor_msgs/PointField datatype codes (its INT8 ... FLOAT64 constants) -> numpy scalar kinds; the byte
# order comes from is_bigendian.
POINTFIELD_KINDS = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FLOAT32 = 7


def pointcloud2_to_array(
    msg, field_names: tuple[str, ...] = ("x", "y", "z"), dtype=np.float64, drop_nonfinite: bool = True
) -> np.ndarray:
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
    with np.errstate(invalid="ignore", over="ignore"):  # garbage bytes (e.g. the wrong byte order) make NaN, inf
        values = np.stack([records[name] for name in field_names], axis=1).astype(dtype, copy=False)
    if drop_nonfinite:
        finite = np.logical_and.reduce([np.isfinite(column) for column in values.T])  # per column: ~5x faster
        if not finite.all():  # the usual cloud keeps all: no copy
            values = values[finite]
    return values


# Per-point time fields of common LiDAR drivers, looked for in this order when time_field is "auto": Ouster
# ("t", ns since the sweep start), Velodyne ("time", s from the stamp), Hesai and RoboSense ("timestamp",
# absolute s), Livox ("offset_time", ns from the stamp).
TIME_FIELDS = ("t", "time", "timestamp", "offset_time")
ABSOLUTE_TIME_S = 1e5  # float times beyond this are absolute stamps (s since the epoch), not offsets


def known_time_field(msg) -> str | None:
    """The first of TIME_FIELDS that the cloud has, if any."""
    names = {field.name for field in msg.fields}
    return next((name for name in TIME_FIELDS if name in names), None)


def unused_time_field(msg, time_field: str) -> str | None:
    """The known time field a cloud carries while `time_field` is "none" (deskewing off), for a hint to the user."""
    return known_time_field(msg) if time_field == "none" else None


def scan_arrays(
    msg, stamp: float, time_field: str = "none", fields: tuple[str, str, str] = ("x", "y", "z")
) -> tuple[np.ndarray, np.ndarray | None]:
    """The finite points (M, 3) of a scan and their firing times (M,) in s from `stamp`, or None when the
    cloud has no time field (or `time_field` is "none"). Integer time fields are nanoseconds, float ones
    seconds (absolute when beyond ABSOLUTE_TIME_S). A named field the cloud lacks is a ConversionError."""
    names = {field.name: field for field in msg.fields}
    if time_field == "auto":
        name = known_time_field(msg)
    else:
        name = None if time_field == "none" else time_field
    if name is None:
        return pointcloud2_to_array(msg, fields), None
    values = pointcloud2_to_array(msg, (*fields, name))
    times = values[:, 3]
    if POINTFIELD_KINDS.get(names[name].datatype, "f")[0] in "iu":
        times = times * 1e-9
    elif len(times) and np.median(np.abs(times)) > ABSOLUTE_TIME_S:
        times = times - stamp
    return values[:, :3], times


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
        kind = POINTFIELD_KINDS.get(field.datatype)
        if kind is None:
            raise ConversionError(f"field '{name}' has unknown PointField datatype {field.datatype}")
        if field.count != 1:
            raise ConversionError(f"field '{name}' has count {field.count}; only scalar fields are read")
        end = field.offset + int(kind[1])
        if end > msg.point_step:
            raise ConversionError(f"field '{name}' ends at byte {end} but point_step is {msg.point_step}")
        formats.append(byte_order + kind)
    return np.dtype(
        {
            "names": list(field_names),
            "formats": formats,
            "offsets": [available[name].offset for name in field_names],
            "itemsize": msg.point_step,
        }
    )


def _rows_without_padding(msg) -> memoryview | np.ndarray:
    """The point bytes of all rows, back to back, after checking their size against the header."""
    packed_row = msg.width * msg.point_step
    if msg.row_step < packed_row:
        raise ConversionError(
            f"row_step {msg.row_step} is smaller than width * point_step = "
            f"{msg.width} * {msg.point_step} = {packed_row}"
        )
    data = memoryview(msg.data).cast("B")
    expected = msg.height * msg.row_step
    if len(data) != expected:
        problem = "truncated" if len(data) < expected else "too long"
        raise ConversionError(
            f"PointCloud2 data is {problem}: {len(data)} bytes, expected height * row_step = "
            f"{msg.height} * {msg.row_step} = {expected}"
        )
    if msg.row_step == packed_row:
        return data
    rows = np.frombuffer(data, dtype=np.uint8).reshape(msg.height, msg.row_step)
    return np.ascontiguousarray(rows[:, :packed_row])


def _rigid(rotation, translation) -> np.ndarray:
    """4x4 matrix from quaternion and vector message parts (Transform and Pose share them)."""
    try:
        return from_quaternion_translation(
            [rotation.x, rotation.y, rotation.z, rotation.w], [translation.x, translation.y, translation.z]
        )
    except ValueError as error:
        raise ConversionError(str(error)) from None


def transform_to_matrix(msg) -> np.ndarray:
    """4x4 float64 matrix of a geometry_msgs/Transform (the quaternion is normalised)."""
    return _rigid(msg.rotation, msg.translation)


def pose_to_matrix(msg) -> np.ndarray:
    """4x4 float64 matrix of a geometry_msgs/Pose (the quaternion is normalised)."""
    return _rigid(msg.orientation, msg.position)


def check_rigid(T: np.ndarray) -> np.ndarray:
    """T as a float64 array, after checking it is a finite 4x4 rigid transform (ConversionError if not)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ConversionError(f"expected a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not (
        np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0 and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0])
    ):
        raise ConversionError(f"matrix is not a rigid transform:\n{T}")
    return T
