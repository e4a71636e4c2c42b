"""Mapping-core results -> the registrar's output messages (what they show: outputs/display.py)."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, TransformStamped
from nav_msgs.msg import Path
from predator_ros_interfaces.msg import LoopClosure
from std_msgs.msg import ColorRGBA, Header
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from predator_ros.geometry.transforms import to_quaternion_xyzw
from predator_ros.mapping import LoopEvent
from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_transform, output_time
from predator_ros.outputs.display import OVERLAP_FIELDS, overlap_columns, score_rgb


def loop_closure(event: LoopEvent, stamp: Time, frame_id: str) -> LoopClosure:
    """LoopClosure of a verified pair; reason is "" when accepted (as the message defines), else why not."""
    msg = LoopClosure(header=Header(stamp=stamp, frame_id=frame_id), source_id=event.source_id,
                      target_id=event.target_id, source_stamp=output_time(event.source_stamp),
                      target_stamp=output_time(event.target_stamp), accepted=bool(event.accepted),
                      reason="" if event.accepted else event.reason)
    if np.all(np.isfinite(event.T_target_source)):  # NaN when the verifier failed: identity is left
        msg.t_target_source = matrix_to_transform(event.T_target_source)
    msg.covariance = [float(v) for v in np.asarray(event.covariance, dtype=float).reshape(36)]
    msg.source_overlap, msg.target_overlap = float(event.source_overlap), float(event.target_overlap)
    msg.inlier_count = max(int(event.num_inliers), 0)
    msg.inlier_ratio, msg.fitness, msg.rmse = float(event.inlier_ratio), float(event.fitness), float(event.rmse)
    return msg


def overlap_cloud(event: LoopEvent, frame_id: str, stamp: Time):
    """PointCloud2 (OVERLAP_FIELDS) of both clouds of a verified pair in the target keyframe frame;
    None when the verifier produced no result."""
    columns = overlap_columns(event)
    return None if columns is None else array_to_pointcloud2(columns, frame_id=frame_id, stamp=stamp,
                                                             field_names=OVERLAP_FIELDS)


def loop_markers(accepted: list[tuple[int, int, float]], rejected: list[tuple[int, int, float]],
                 positions: np.ndarray, header: Header) -> MarkerArray:
    """Two LINE_LIST markers between keyframe positions (map frame): namespace 'accepted' (wide, coloured
    by LoopEvent.edge_score) and 'rejected' (thin, translucent); edges are (source id, target id, score)."""
    markers = []
    for marker_id, (namespace, edges, width, alpha) in enumerate((("accepted", accepted, 0.4, 1.0),
                                                                   ("rejected", rejected, 0.1, 0.4))):
        marker = Marker(header=header, ns=namespace, id=marker_id, type=Marker.LINE_LIST)
        marker.pose.orientation.w = 1.0
        marker.scale.x = width
        edges = [edge for edge in edges if max(edge[0], edge[1]) < len(positions)]
        if not edges:
            marker.action = Marker.DELETE
        for source_id, target_id, score in edges:
            colour = ColorRGBA(a=alpha)
            colour.r, colour.g, colour.b = score_rgb(score)
            for keyframe_id in (source_id, target_id):
                marker.points.append(Point(x=float(positions[keyframe_id, 0]), y=float(positions[keyframe_id, 1]),
                                           z=float(positions[keyframe_id, 2])))
                marker.colors.append(colour)
        markers.append(marker)
    return MarkerArray(markers=markers)


def _poses(T: np.ndarray) -> list[Pose]:
    """Pose messages of (N, 4, 4) rigid transforms, quaternions converted in one batch."""
    if len(T) == 0:
        return []
    quaternions = to_quaternion_xyzw(T[:, :3, :3])
    poses = []
    for (x, y, z), (qx, qy, qz, qw) in zip(T[:, :3, 3].tolist(), quaternions.tolist()):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = x, y, z
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = qx, qy, qz, qw
        poses.append(pose)
    return poses


def keyframe_poses(T_map_base: np.ndarray, header: Header) -> PoseArray:
    """PoseArray of every keyframe's loop-corrected pose, index = keyframe id."""
    return PoseArray(header=header, poses=_poses(T_map_base))


def path(stamps: np.ndarray, T_map_base: np.ndarray, header: Header) -> Path:
    """nav_msgs/Path through the loop-corrected keyframe poses, each stamped with its scan time."""
    return Path(header=header, poses=[PoseStamped(header=Header(stamp=output_time(stamp),
                                                                frame_id=header.frame_id), pose=pose)
                                      for stamp, pose in zip(stamps.tolist(), _poses(T_map_base))])


def map_to_odom(T_map_odom: np.ndarray, stamp: Time, map_frame: str, odom_frame: str) -> TFMessage:
    transform = TransformStamped(header=Header(stamp=stamp, frame_id=map_frame), child_frame_id=odom_frame,
                                 transform=matrix_to_transform(T_map_odom))
    return TFMessage(transforms=[transform])
