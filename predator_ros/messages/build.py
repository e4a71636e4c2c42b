"""The one builder of predator_ros's messages, for any message classes: rclpy's in the node, the
rosbags typestore's in bags (the replay's output bag, kitti_to_bag). What loop outputs show comes
from messages/display.py; stamps are integer nanoseconds (messages/stamps.py).
"""

from __future__ import annotations

import json
from typing import Protocol

import numpy as np

from predator_ros.geometry.transforms import to_quaternion_xyzw
from predator_ros.messages.decode import FLOAT32
from predator_ros.messages.display import OVERLAP_FIELDS, overlap_columns, score_rgb
from predator_ros.messages.stamps import output_nanoseconds, sec_nanosec

LOOP_CLOSURE = "predator_ros_interfaces/msg/LoopClosure"


class MessageTypes(Protocol):
    """Message classes by ROS name, e.g. "std_msgs/msg/Header"."""

    def type(self, msgtype: str) -> type:
        """The class of `msgtype` (its constants, e.g. Marker.LINE_LIST, are class attributes)."""

    def new(self, msgtype: str, **fields):
        """A `msgtype` message with the given fields (numpy arrays for numeric arrays), the rest default."""


class MessageBuilder:
    """Messages from numpy and mapping results, built with the given message classes."""

    def __init__(self, types: MessageTypes):
        self.types = types
        self.new = types.new

    # --- parts ------------------------------------------------------------------------------------------
    def time(self, stamp_ns: int):
        sec, nanosec = sec_nanosec(stamp_ns)
        return self.new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)

    def header(self, stamp_ns: int, frame_id: str):
        return self.new("std_msgs/msg/Header", stamp=self.time(stamp_ns), frame_id=frame_id)

    def poses(self, T: np.ndarray) -> list:
        """geometry_msgs/Pose of each of (N, 4, 4) rigid transforms (quaternions converted in one batch)."""
        T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
        if len(T) == 0:
            return []
        quaternions = to_quaternion_xyzw(T[:, :3, :3])
        return [
            self.new(
                "geometry_msgs/msg/Pose",
                position=self.new("geometry_msgs/msg/Point", x=x, y=y, z=z),
                orientation=self.new("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
            )
            for (x, y, z), (qx, qy, qz, qw) in zip(T[:, :3, 3].tolist(), quaternions.tolist())
        ]

    def pose(self, T: np.ndarray):
        return self.poses(T)[0]

    def transform(self, T: np.ndarray):
        """geometry_msgs/Transform of a 4x4 rigid transform."""
        pose = self.pose(T)
        p = pose.position
        return self.new(
            "geometry_msgs/msg/Transform",
            rotation=pose.orientation,
            translation=self.new("geometry_msgs/msg/Vector3", x=p.x, y=p.y, z=p.z),
        )

    def transform_stamped(self, T_parent_child: np.ndarray, stamp_ns: int, parent: str, child: str):
        """geometry_msgs/TransformStamped parent -> child (the pose of `child` in `parent`)."""
        return self.new(
            "geometry_msgs/msg/TransformStamped",
            header=self.header(stamp_ns, parent),
            child_frame_id=child,
            transform=self.transform(T_parent_child),
        )

    def tf(self, transforms: list):
        return self.new("tf2_msgs/msg/TFMessage", transforms=list(transforms))

    # --- inputs and test data -----------------------------------------------------------------------------
    def pointcloud2(self, values: np.ndarray, field_names: tuple[str, ...], stamp_ns: int, frame_id: str):
        """Unorganised PointCloud2, one little-endian float32 field per column of (N, k) `values`."""
        values = np.ascontiguousarray(values, dtype="<f4")
        step = 4 * len(field_names)
        fields = [
            self.new("sensor_msgs/msg/PointField", name=name, offset=4 * k, datatype=FLOAT32, count=1)
            for k, name in enumerate(field_names)
        ]
        return self.new(
            "sensor_msgs/msg/PointCloud2",
            header=self.header(stamp_ns, frame_id),
            height=1,
            width=len(values),
            fields=fields,
            is_bigendian=False,
            point_step=step,
            row_step=step * len(values),
            data=values.view(np.uint8).reshape(-1),
            is_dense=bool(np.isfinite(values).all()),
        )

    def odometry(self, T_frame_child: np.ndarray, stamp_ns: int, frame_id: str, child_frame_id: str):
        """nav_msgs/Odometry whose pose is T_frame_child; twist and covariances are left zero."""
        pose = self.new("geometry_msgs/msg/PoseWithCovariance", pose=self.pose(T_frame_child), covariance=np.zeros(36))
        return self.new(
            "nav_msgs/msg/Odometry", header=self.header(stamp_ns, frame_id), child_frame_id=child_frame_id, pose=pose
        )

    # --- the registrar's outputs ------------------------------------------------------------------------
    def loop_closure(self, event, stamp_ns: int, frame_id: str):
        """LoopClosure of a verified pair; reason is "" when accepted (as the message defines), else why not.
        The transform is left identity when the verifier produced none (NaN)."""
        finite = bool(np.all(np.isfinite(event.T_target_source)))
        return self.new(
            LOOP_CLOSURE,
            header=self.header(stamp_ns, frame_id),
            source_id=int(event.source_id),
            target_id=int(event.target_id),
            source_stamp=self.time(output_nanoseconds(event.source_stamp)),
            target_stamp=self.time(output_nanoseconds(event.target_stamp)),
            t_target_source=self.transform(event.T_target_source if finite else np.eye(4)),
            covariance=np.asarray(event.covariance, dtype=np.float64).reshape(36),
            source_overlap=float(event.source_overlap),
            target_overlap=float(event.target_overlap),
            inlier_count=max(int(event.num_inliers), 0),
            inlier_ratio=float(event.inlier_ratio),
            fitness=float(event.fitness),
            rmse=float(event.rmse),
            accepted=bool(event.accepted),
            reason="" if event.accepted else event.reason,
        )

    def overlap_cloud(self, event, frame_id: str):
        """PointCloud2 (OVERLAP_FIELDS) of both clouds of a verified pair in the target keyframe frame,
        stamped with the target keyframe's stamp; None when the verifier produced no result."""
        columns = overlap_columns(event)
        if columns is None:
            return None
        return self.pointcloud2(columns, OVERLAP_FIELDS, output_nanoseconds(event.target_stamp), frame_id)

    def loop_markers(
        self,
        accepted: list[tuple[int, int, float]],
        rejected: list[tuple[int, int, float]],
        positions: np.ndarray,
        stamp_ns: int,
        frame_id: str,
    ):
        """Two LINE_LIST markers between keyframe positions: namespace 'accepted' (wide, coloured by
        LoopEvent.edge_score) and 'rejected' (thin, translucent); edges are (source id, target id, score)."""
        marker_type = self.types.type("visualization_msgs/msg/Marker")
        markers = []
        for marker_id, (namespace, edges, width, alpha) in enumerate(
            (("accepted", accepted, 0.4, 1.0), ("rejected", rejected, 0.1, 0.4))
        ):
            edges = [edge for edge in edges if max(edge[0], edge[1]) < len(positions)]
            points = [
                self.new("geometry_msgs/msg/Point", x=x, y=y, z=z)
                for s, t, _ in edges
                for x, y, z in (positions[s, :3].tolist(), positions[t, :3].tolist())
            ]
            colours = [colour for *_, score in edges for colour in [self._colour(score, alpha)] * 2]
            markers.append(
                self.new(
                    "visualization_msgs/msg/Marker",
                    header=self.header(stamp_ns, frame_id),
                    ns=namespace,
                    id=marker_id,
                    type=marker_type.LINE_LIST,
                    action=marker_type.ADD if edges else marker_type.DELETE,
                    pose=self.pose(np.eye(4)),
                    scale=self.new("geometry_msgs/msg/Vector3", x=width),
                    points=points,
                    colors=colours,
                )
            )
        return self.new("visualization_msgs/msg/MarkerArray", markers=markers)

    def _colour(self, score: float, alpha: float):
        r, g, b = score_rgb(score)
        return self.new("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=alpha)

    def keyframe_poses(self, T_map_base: np.ndarray, stamp_ns: int, frame_id: str):
        """PoseArray of every keyframe's loop-corrected pose, index = keyframe id."""
        return self.new(
            "geometry_msgs/msg/PoseArray", header=self.header(stamp_ns, frame_id), poses=self.poses(T_map_base)
        )

    def path(self, stamps: np.ndarray, T_map_base: np.ndarray, stamp_ns: int, frame_id: str):
        """nav_msgs/Path through the loop-corrected keyframe poses, each stamped with its scan time."""
        poses = [
            self.new(
                "geometry_msgs/msg/PoseStamped", header=self.header(output_nanoseconds(stamp), frame_id), pose=pose
            )
            for stamp, pose in zip(np.asarray(stamps).tolist(), self.poses(T_map_base))
        ]
        return self.new("nav_msgs/msg/Path", header=self.header(stamp_ns, frame_id), poses=poses)

    def map_to_odom(self, T_map_odom: np.ndarray, stamp_ns: int, map_frame: str, odom_frame: str):
        return self.tf([self.transform_stamped(T_map_odom, stamp_ns, map_frame, odom_frame)])

    def stats(self, values: dict):
        return self.new("std_msgs/msg/String", data=json.dumps(values))
