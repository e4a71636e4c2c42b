"""numpy <-> ROS 2 messages of the rosbags typestore, for writing and reading bags without rclpy.

Messages are the rosbags Kilted typestore's own classes (serialise them with
`typestore.serialize_cdr(msg, msg.__msgtype__)`). Stamps are integer nanoseconds, so times of
the order of 1.7e9 s keep their nanoseconds (a float64 there only resolves about 0.2 us).
The PointCloud2 layout written here is the one `kitti_to_bag` records: x, y, z, intensity as
little-endian float32, point_step 16. For clouds of any other layout use
predator_ros.ros.conversions.pointcloud2_to_array, which reads rosbags messages too.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from rosbags.typesys import Stores, get_typestore

from predator_ros.geometry.transforms import from_quaternion_translation, to_quaternion_translation

XYZI_FIELDS = ("x", "y", "z", "intensity")
NANOSECONDS = 1_000_000_000


@lru_cache(maxsize=1)
def kilted_typestore():
    """The rosbags typestore of ROS 2 Kilted message definitions (built once)."""
    return get_typestore(Stores.ROS2_KILTED)


def _types():
    return kilted_typestore().types


def header(stamp_ns: int, frame_id: str):
    """std_msgs/Header at an integer-nanosecond stamp."""
    t = _types()
    sec, nanosec = divmod(int(stamp_ns), NANOSECONDS)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                    frame_id=frame_id)


def stamp_ns(msg_header) -> int:
    """Integer nanoseconds of a Header's stamp."""
    return msg_header.stamp.sec * NANOSECONDS + msg_header.stamp.nanosec


def pointcloud2_from_xyzi(xyzi: np.ndarray, stamp: int, frame_id: str = "velodyne"):
    """Unorganised sensor_msgs/PointCloud2 of an (N, 4) x, y, z, intensity array (stored float32)."""
    xyzi = np.asarray(xyzi)
    if xyzi.ndim != 2 or xyzi.shape[1] != 4:
        raise ValueError(f"points must have shape (N, 4) (x, y, z, intensity), got {xyzi.shape}")
    values = np.ascontiguousarray(xyzi, dtype="<f4")
    t = _types()
    field = t["sensor_msgs/msg/PointField"]
    fields = [field(name=name, offset=4 * k, datatype=field.FLOAT32, count=1) for k, name in enumerate(XYZI_FIELDS)]
    return t["sensor_msgs/msg/PointCloud2"](
        header=header(stamp, frame_id), height=1, width=len(values), fields=fields, is_bigendian=False,
        point_step=16, row_step=16 * len(values), data=values.view(np.uint8).reshape(-1),
        is_dense=bool(np.isfinite(values).all()))


def xyzi_from_pointcloud2(msg) -> np.ndarray:
    """(N, 4) float32 points of a PointCloud2 in the layout of `pointcloud2_from_xyzi`."""
    layout = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    expected = [(name, 4 * k, 7, 1) for k, name in enumerate(XYZI_FIELDS)]  # 7 = PointField.FLOAT32
    if layout != expected or msg.point_step != 16 or msg.is_bigendian:
        raise ValueError(f"PointCloud2 layout {layout} (point_step {msg.point_step}) is not packed "
                         "little-endian float32 x, y, z, intensity; use conversions.pointcloud2_to_array")
    if len(msg.data) != 16 * msg.width * msg.height:
        raise ValueError(f"PointCloud2 data has {len(msg.data)} bytes for {msg.width * msg.height} points")
    return np.frombuffer(np.asarray(msg.data, dtype=np.uint8).tobytes(), dtype="<f4").reshape(-1, 4)


def _vector(cls, values):
    x, y, z = (float(v) for v in values)
    return cls(x=x, y=y, z=z)


def _rigid_parts(T: np.ndarray, vector_type: str):
    """(translation as a `vector_type` message, rotation as a Quaternion) of a 4x4 transform."""
    t = _types()
    quaternion, offset = to_quaternion_translation(T)
    x, y, z, w = quaternion.tolist()
    return _vector(t[vector_type], offset), t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _matrix(rotation, translation) -> np.ndarray:
    return from_quaternion_translation([rotation.x, rotation.y, rotation.z, rotation.w],
                                       [translation.x, translation.y, translation.z])


def pose_from_matrix(T: np.ndarray):
    """geometry_msgs/Pose of a 4x4 transform."""
    position, orientation = _rigid_parts(T, "geometry_msgs/msg/Point")
    return _types()["geometry_msgs/msg/Pose"](position=position, orientation=orientation)


def odometry_from_matrix(T_frame_child: np.ndarray, stamp: int, frame_id: str = "world",
                         child_frame_id: str = "velodyne"):
    """nav_msgs/Odometry whose pose is T_frame_child; twist and covariances are left zero."""
    t = _types()
    zero = _vector(t["geometry_msgs/msg/Vector3"], (0, 0, 0))
    return t["nav_msgs/msg/Odometry"](
        header=header(stamp, frame_id), child_frame_id=child_frame_id,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose_from_matrix(T_frame_child), covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=np.zeros(36)))


def matrix_from_odometry(msg) -> np.ndarray:
    """T_frame_child (4x4 float64) of a nav_msgs/Odometry."""
    return _matrix(msg.pose.pose.orientation, msg.pose.pose.position)


def transform_stamped_from_matrix(T_parent_child: np.ndarray, stamp: int, parent: str, child: str):
    """geometry_msgs/TransformStamped parent -> child (the pose of `child` in `parent`)."""
    t = _types()
    translation, rotation = _rigid_parts(T_parent_child, "geometry_msgs/msg/Vector3")
    return t["geometry_msgs/msg/TransformStamped"](
        header=header(stamp, parent), child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](translation=translation, rotation=rotation))


def matrix_from_transform_stamped(msg) -> np.ndarray:
    """T_parent_child (4x4 float64) of a geometry_msgs/TransformStamped."""
    return _matrix(msg.transform.rotation, msg.transform.translation)


def tf_message(transforms: list):
    """tf2_msgs/TFMessage holding the given TransformStamped messages."""
    return _types()["tf2_msgs/msg/TFMessage"](transforms=list(transforms))
