"""The replay's output bag: every output topic of the registrar node, written with rosbags (no rclpy).

Topics and types are the node's (messages/topics.py), under its name (default /registrar), and the
messages are built by the node's builder (messages/build.py) over the rosbags typestore. Latched
topics are offered transient-local, as the node does, so `ros2 bag play` serves them to late
subscribers.
"""

from __future__ import annotations

from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer

from predator_ros.bags.typestore import kilted_typestore
from predator_ros.messages.topics import LATCHED, OUTPUT_TYPES, topic_name

_NO_TIME = QosTime(sec=0, nsec=0)
LATCHED_QOS = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    _NO_TIME,
    _NO_TIME,
    QosLiveliness.AUTOMATIC,
    _NO_TIME,
    False,
)


class OutputBag:
    """An mcap rosbag2 being written; topics are added on first use. Close it to finish the file."""

    def __init__(self, path: Path, node_name: str = "/registrar"):
        self.path, self.node_name = Path(path), "/" + node_name.strip("/")
        self.typestore = kilted_typestore()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def topic(self, name: str) -> str:
        return topic_name(name, self.node_name)

    def write_raw(self, name: str, stamp_ns: int, data: bytes, msgtype: str | None = None) -> None:
        """Write already serialised (CDR) message bytes to the output topic `name` ('tf' for /tf)."""
        topic = self.topic(name)
        if topic not in self._connections:
            msgtype = msgtype or OUTPUT_TYPES[name]
            qos = [LATCHED_QOS] if name in LATCHED else []
            self._connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=qos
            )
            self.counts[topic] = 0
        self.writer.write(self._connections[topic], int(stamp_ns), data)
        self.counts[topic] += 1

    def write(self, name: str, stamp_ns: int, msg) -> None:
        self.write_raw(name, stamp_ns, self.typestore.serialize_cdr(msg, msg.__msgtype__), msg.__msgtype__)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
