"""The ROS 2 message classes of bags: the rosbags Kilted typestore plus predator_ros_interfaces, and the
message builder over them (no rclpy).

Serialise a message with `kilted_typestore().serialize_cdr(msg, msg.__msgtype__)`. The
predator_ros_interfaces/msg/LoopClosure definition is registered from its .msg file, so bags carry
the definition and any tool can decode it.
"""

from __future__ import annotations

import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from predator_ros.messages.build import LOOP_CLOSURE, MessageBuilder
from predator_ros.messages.decode import pose_to_matrix

_NUMPY_TYPES = {
    "float32": np.float32,
    "float64": np.float64,
    "int8": np.int8,
    "uint8": np.uint8,
    "byte": np.uint8,
    "char": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "bool": np.bool_,
}


def interface_definition(name: str) -> str:
    """Text of predator_ros_interfaces/msg/<name>.msg: installed (ament share) or in the source tree."""
    for root in (Path(sys.prefix) / "share", Path(__file__).resolve().parents[2]):
        path = root / "predator_ros_interfaces" / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise FileNotFoundError(f"predator_ros_interfaces/msg/{name}.msg not found (install predator_ros_interfaces)")


@lru_cache(maxsize=1)
def kilted_typestore():
    """Kilted message types plus predator_ros_interfaces/msg/LoopClosure (built once)."""
    typestore = get_typestore(Stores.ROS2_KILTED)
    typestore.register(get_types_from_msg(interface_definition("LoopClosure"), LOOP_CLOSURE))
    return typestore


class TypestoreTypes:
    """MessageTypes of the rosbags typestore: every field a message leaves out is zero / empty."""

    def type(self, msgtype: str) -> type:
        return kilted_typestore().types[msgtype]

    def new(self, msgtype: str, **values):
        _, fields = kilted_typestore().fielddefs[msgtype]
        return self.type(msgtype)(
            **{name: values[name] if name in values else self._default(*desc) for name, desc in fields}
        )

    def _default(self, nodetype, detail):
        if nodetype == Nodetype.BASE:
            return "" if detail[0] == "string" else _NUMPY_TYPES[detail[0]](0).item()
        if nodetype == Nodetype.NAME:
            return self.new(detail)
        (subtype, subdetail), length = detail
        count = length if nodetype == Nodetype.ARRAY else 0
        if subtype == Nodetype.BASE and subdetail[0] in _NUMPY_TYPES:
            return np.zeros(count, dtype=_NUMPY_TYPES[subdetail[0]])
        return [self._default(subtype, subdetail) for _ in range(count)]


BAG_MESSAGES = MessageBuilder(TypestoreTypes())


def as_published(T: np.ndarray) -> np.ndarray:
    """T after a trip through a geometry_msgs/Pose, as the node reads a published odometry pose."""
    return pose_to_matrix(BAG_MESSAGES.pose(T))
