"""The replay's output bag: every output topic of the registrar node, written with rosbags (no rclpy).

Topics and types are the node's (predator_ros/ros/publishers.py), under its name (default
/registrar): loop_closures, overlap_cloud, loop_markers, keyframes, path, stats, and /tf. The
predator_ros_interfaces/LoopClosure definition is registered from its .msg file into the Kilted
typestore of bags.typestore, so the bag carries the definition and any tool can decode it. Latched topics
(markers, keyframes, path) are offered transient-local, as the node does, so `ros2 bag play`
serves them to late subscribers. What the messages show comes from outputs.display, as the node's.
"""

from __future__ import annotations

import json
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
from rosbags.interfaces import Nodetype, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg

from predator_ros.mapping import LoopEvent
from predator_ros.bags.typestore import (header, kilted_typestore, pose_from_matrix, tf_message,
                                          transform_stamped_from_matrix)
from predator_ros.outputs.display import score_rgb

LOOP_CLOSURE = "predator_ros_interfaces/msg/LoopClosure"
OUTPUT_TYPES = {"loop_closures": LOOP_CLOSURE, "overlap_cloud": "sensor_msgs/msg/PointCloud2",
                "loop_markers": "visualization_msgs/msg/MarkerArray", "keyframes": "geometry_msgs/msg/PoseArray",
                "path": "nav_msgs/msg/Path", "stats": "std_msgs/msg/String"}
LATCHED = ("loop_markers", "keyframes", "path")
_NO_TIME = QosTime(sec=0, nsec=0)
LATCHED_QOS = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, _NO_TIME,
                  _NO_TIME, QosLiveliness.AUTOMATIC, _NO_TIME, False)
_NUMPY_TYPES = {"float32": np.float32, "float64": np.float64, "int8": np.int8, "uint8": np.uint8, "byte": np.uint8,
                "char": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
                "int64": np.int64, "uint64": np.uint64, "bool": np.bool_}


def interface_definition(name: str) -> str:
    """Text of predator_ros_interfaces/msg/<name>.msg: installed (ament share) or in the source tree."""
    for root in (Path(sys.prefix) / "share", Path(__file__).resolve().parents[2]):
        path = root / "predator_ros_interfaces" / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise FileNotFoundError(f"predator_ros_interfaces/msg/{name}.msg not found (install predator_ros_interfaces)")


@lru_cache(maxsize=1)
def output_typestore():
    """Kilted message types plus predator_ros_interfaces/msg/LoopClosure (registered once, additively)."""
    typestore = kilted_typestore()
    if LOOP_CLOSURE not in typestore.types:
        typestore.register(get_types_from_msg(interface_definition("LoopClosure"), LOOP_CLOSURE))
    return typestore


def build(msgtype: str, **values):
    """A typestore message of `msgtype` with the given fields and every other field zero/empty."""
    typestore = output_typestore()
    _, fields = typestore.fielddefs[msgtype]
    return typestore.types[msgtype](**{name: values[name] if name in values else _default(*desc)
                                       for name, desc in fields})


def _default(nodetype, detail):
    if nodetype == Nodetype.BASE:
        return "" if detail[0] == "string" else _NUMPY_TYPES[detail[0]](0).item()
    if nodetype == Nodetype.NAME:
        return build(detail)
    (subtype, subdetail), length = detail
    count = length if nodetype == Nodetype.ARRAY else 0
    if subtype == Nodetype.BASE and subdetail[0] in _NUMPY_TYPES:
        return np.zeros(count, dtype=_NUMPY_TYPES[subdetail[0]])
    return [_default(subtype, subdetail) for _ in range(count)]


class OutputBag:
    """An mcap rosbag2 being written; topics are added on first use. Close it to finish the file."""

    def __init__(self, path: Path, node_name: str = "/registrar"):
        self.path, self.node_name = Path(path), "/" + node_name.strip("/")
        self.typestore = output_typestore()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def topic(self, name: str) -> str:
        return "/tf" if name == "tf" else f"{self.node_name}/{name}"

    def write_raw(self, name: str, stamp_ns: int, data: bytes, msgtype: str | None = None) -> None:
        """Write already serialised (CDR) message bytes to the output topic `name` ('tf' for /tf)."""
        topic = self.topic(name)
        if topic not in self._connections:
            msgtype = msgtype or OUTPUT_TYPES.get(name, "tf2_msgs/msg/TFMessage")
            qos = [LATCHED_QOS] if name in LATCHED else []
            self._connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                                  offered_qos_profiles=qos)
            self.counts[topic] = 0
        self.writer.write(self._connections[topic], int(stamp_ns), data)
        self.counts[topic] += 1

    def write(self, name: str, stamp_ns: int, msg) -> None:
        self.write_raw(name, stamp_ns, self.typestore.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def _time(stamp_s: float):
    sec = int(np.floor(stamp_s))
    return build("builtin_interfaces/msg/Time", sec=sec, nanosec=min(int(round((stamp_s - sec) * 1e9)), 999_999_999))


def loop_closure(event: LoopEvent, stamp_ns: int, frame_id: str):
    """LoopClosure of a verified pair, as the node publishes it (reason empty when accepted)."""
    finite = bool(np.all(np.isfinite(event.T_target_source)))
    transform = transform_stamped_from_matrix(event.T_target_source if finite else np.eye(4), 0, "", "").transform
    return build(LOOP_CLOSURE, header=header(stamp_ns, frame_id), source_id=event.source_id,
                 target_id=event.target_id, source_stamp=_time(event.source_stamp),
                 target_stamp=_time(event.target_stamp), t_target_source=transform,
                 covariance=np.asarray(event.covariance, dtype=np.float64).reshape(36),
                 source_overlap=float(event.source_overlap), target_overlap=float(event.target_overlap),
                 inlier_count=max(int(event.num_inliers), 0), inlier_ratio=float(event.inlier_ratio),
                 fitness=float(event.fitness), rmse=float(event.rmse), accepted=bool(event.accepted),
                 reason="" if event.accepted else event.reason)


def pointcloud2(values: np.ndarray, field_names: tuple[str, ...], stamp_ns: int, frame_id: str):
    """Unorganised PointCloud2 with one little-endian float32 field per column of (N, k) `values`."""
    values = np.ascontiguousarray(values, dtype="<f4")
    fields = [build("sensor_msgs/msg/PointField", name=name, offset=4 * k, datatype=7, count=1)  # 7: FLOAT32
              for k, name in enumerate(field_names)]
    return build("sensor_msgs/msg/PointCloud2", header=header(stamp_ns, frame_id), height=1, width=len(values),
                 fields=fields, point_step=4 * len(field_names), row_step=4 * len(field_names) * len(values),
                 data=values.view(np.uint8).reshape(-1), is_dense=bool(np.isfinite(values).all()))


def _colour(score: float, alpha: float):
    r, g, b = score_rgb(score)
    return build("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=alpha)


def loop_markers(accepted: list[tuple[int, int, float]], rejected: list[tuple[int, int, float]],
                 positions: np.ndarray, stamp_ns: int, frame_id: str):
    """MarkerArray of two LINE_LISTs, 'accepted' (wide, coloured by score) and 'rejected' (thin)."""
    markers = []
    for marker_id, (namespace, edges, width, alpha) in enumerate((("accepted", accepted, 0.4, 1.0),
                                                                   ("rejected", rejected, 0.1, 0.4))):
        edges = [edge for edge in edges if max(edge[0], edge[1]) < len(positions)]
        points = [build("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2]))
                  for s, t, _ in edges for p in (positions[s], positions[t])]
        colours = [colour for *_, score in edges for colour in [_colour(score, alpha)] * 2]
        markers.append(build("visualization_msgs/msg/Marker", header=header(stamp_ns, frame_id), ns=namespace,
                             id=marker_id, type=5, action=0 if edges else 2,  # LINE_LIST; ADD or DELETE
                             pose=pose_from_matrix(np.eye(4)), scale=build("geometry_msgs/msg/Vector3", x=width),
                             points=points, colors=colours))
    return build("visualization_msgs/msg/MarkerArray", markers=markers)


def keyframe_poses(T_map_base: np.ndarray, stamp_ns: int, frame_id: str):
    return build("geometry_msgs/msg/PoseArray", header=header(stamp_ns, frame_id),
                 poses=[pose_from_matrix(T) for T in T_map_base])


def path(stamps: np.ndarray, T_map_base: np.ndarray, stamp_ns: int, frame_id: str):
    poses = [build("geometry_msgs/msg/PoseStamped", header=header(int(round(s * 1e9)), frame_id),
                   pose=pose_from_matrix(T)) for s, T in zip(stamps.tolist(), T_map_base)]
    return build("nav_msgs/msg/Path", header=header(stamp_ns, frame_id), poses=poses)


def map_to_odom(T_map_odom: np.ndarray, stamp_ns: int, map_frame: str, odom_frame: str):
    return tf_message([transform_stamped_from_matrix(T_map_odom, stamp_ns, map_frame, odom_frame)])


def stats(values: dict):
    return build("std_msgs/msg/String", data=json.dumps(values))
