"""rclpy messages from numpy: the message builder (predator_ros/messages/build.py) over rclpy's classes.

Decoding works on any message object and lives in predator_ros/messages/decode.py; these writers add
the checks a user's numpy input needs (shape, rigidity, stamp range) and raise ConversionError.
"""

from __future__ import annotations

import array
import importlib
from functools import cache

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Transform
from sensor_msgs.msg import PointCloud2

from predator_ros.messages.build import MessageBuilder
from predator_ros.messages.decode import ConversionError, check_rigid
from predator_ros.messages.stamps import to_nanoseconds


class RclpyTypes:
    """MessageTypes of the rclpy message packages ("pkg/msg/Name" -> pkg.msg.Name)."""

    @staticmethod
    @cache
    def type(msgtype: str) -> type:
        package, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)

    def new(self, msgtype: str, **fields):
        for name, value in fields.items():
            if isinstance(value, np.ndarray) and value.dtype == np.uint8:
                fields[name] = array.array("B", value.tobytes())  # array.array skips the per-byte checks
        return self.type(msgtype)(**fields)


ROS_MESSAGES = MessageBuilder(RclpyTypes())


def seconds_to_time(seconds: float) -> Time:
    """builtin_interfaces/Time of a time in [0, 2^31) s, rounded to the nanosecond."""
    try:
        return ROS_MESSAGES.time(to_nanoseconds(seconds))
    except ValueError as error:
        raise ConversionError(str(error)) from None


def array_to_pointcloud2(
    points: np.ndarray, frame_id: str = "", stamp: Time | None = None, field_names: tuple[str, ...] | None = None
) -> PointCloud2:
    """Unorganised PointCloud2 with one float32 field per column of an (N, k) array.

    field_names defaults to ("x", "y", "z") and must be given when k != 3, e.g. ("x", "y", "z", "intensity").
    """
    points = np.asarray(points)
    field_names = ("x", "y", "z") if field_names is None else tuple(field_names)
    if points.ndim != 2 or points.shape[1] != len(field_names):
        raise ConversionError(
            f"points must have shape (N, {len(field_names)}) for fields {field_names}, got {points.shape}"
        )
    if len(set(field_names)) != len(field_names):
        raise ConversionError(f"field names must be unique, got {field_names}")
    stamp_ns = 0 if stamp is None else stamp.sec * 1_000_000_000 + stamp.nanosec
    return ROS_MESSAGES.pointcloud2(points, field_names, stamp_ns, frame_id)


def matrix_to_transform(T: np.ndarray) -> Transform:
    """geometry_msgs/Transform of a 4x4 rigid transform."""
    return ROS_MESSAGES.transform(check_rigid(T))


def matrix_to_pose(T: np.ndarray) -> Pose:
    """geometry_msgs/Pose of a 4x4 rigid transform."""
    return ROS_MESSAGES.pose(check_rigid(T))
