"""The ROS side of `replay_bag --realtime` (predator_ros/replay/realtime.py): a node that publishes the bag
into a running registrar with /clock, and records every output topic of the registrar as received,
plus the few messages the replay decodes to evaluate the run, and the registrar's parameters.

The bag is decoded and every message serialised once, before the clock starts (`load`): playing then only
sleeps and publishes bytes, so a bag of 64-beam clouds keeps its rate (decoding 120 k points per cloud while
playing took three times the bag's length on 2 cores). The node's ~/stats are read before and after, so the
replay can say how many of the clouds sent reached the node (`node_counts`)."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2

from predator_ros.bags.reader import ReplayError, UsageError
from predator_ros.bags.typestore import as_published
from predator_ros.evaluation import Trajectory
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.messages.stamps import output_nanoseconds
from predator_ros.messages.topics import LATCHED, OUTPUT_TYPES, topic_name
from predator_ros.node_settings import registrar_specs
from predator_ros.ros.conversions import ROS_MESSAGES, RclpyTypes

DISCOVERY_TIMEOUT_S = 30.0
QUIET_REPORTS = 2  # ~/stats in a row that did not change, with nothing waiting: the node is done
# What changes when the node works.
STATS_PARTS = ("counts", "rejected", "dropped", "evictions", "odometry_breaks", "node")


@dataclass
class Played:
    """What went out: odometry poses as published, ground truth, voxelised clouds by stamp, and a fault."""

    odometry: Trajectory = field(default_factory=Trajectory)
    truth: Trajectory = field(default_factory=Trajectory)
    clouds: dict = field(default_factory=dict)
    scans: int = 0
    clouds_sent: int = 0
    late_s: float = 0.0  # how far the latest message went out behind the bag's schedule, at most
    wall_s: float = 0.0  # from the first message to the last
    cpu_s: float = 0.0  # the player's own CPU over that time
    fault: str | None = None
    interrupted: bool = False


@dataclass
class Outgoing:
    """One message ready to go: its bag stamp, the publisher's name and the serialised message."""

    stamp: float
    topic: str  # "points" or "odometry"
    data: bytes


def node_counts(stats) -> dict | None:
    """The counters of a ~/stats message that say what the node did, or None without one."""
    if stats is None:
        return None
    values = json.loads(stats.data)
    return {part: values.get(part, {}) for part in STATS_PARTS}


def work_counts(counts: dict) -> dict:
    """node_counts less the node's CPU seconds, which grow while it idles."""
    return {**counts, "node": {name: value for name, value in counts["node"].items() if name != "cpu_s"}}


class RealtimePlayer:
    """Publishes the bag into the registrar (clouds, odometry, /clock) and records its outputs."""

    def __init__(self, args):
        self.args = args
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("replay_bag", context=self.context)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.clock = self.node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        self.points = self.node.create_publisher(
            PointCloud2, args.points_topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        )
        self.odometry = self.node.create_publisher(Odometry, args.odom_topic, reliable)
        self.recorder = Recorder(self.node, args.node_name)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait_for_node(self) -> dict | None:
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while self.points.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.points.get_subscription_count() == 0:
            raise UsageError(
                f"no registrar listens on {self.args.points_topic} (waited {DISCOVERY_TIMEOUT_S:.0f} s); "
                "start it with: registrar --ros-args -p use_sim_time:=true -p reliability:=reliable "
                f"-p odometry_topic:={self.args.odom_topic} -r points:={self.args.points_topic}"
            )
        return node_settings(self.node, "/" + self.args.node_name.strip("/"))

    def send_clock(self, stamp: float) -> None:
        self.recorder.now_ns = output_nanoseconds(stamp)
        self.clock.publish(Clock(clock=ROS_MESSAGES.time(self.recorder.now_ns)))

    def load(self, prepared, voxel_size: float, progress) -> tuple[list[Outgoing], Played]:
        """Decode the bag and serialise what goes out, before the clock starts; a fault in the bag ends the
        list there (what came before it is still played)."""
        played, outgoing = Played(), []
        try:
            for message in prepared.bag.messages():
                if message.kind == "scan":
                    played.scans += 1
                    progress.update(1)
                    if message.points is None or not len(message.points):
                        continue
                    outgoing.append(Outgoing(message.stamp, "points", self._cloud_bytes(message)))
                    played.clouds[round(message.stamp, 6)] = voxel_downsample(message.points, voxel_size)
                elif message.kind == "odometry":
                    played.odometry.add(message.stamp, message.T)
                    data = message.raw if message.cdr else self._odometry_bytes(message, message.T)
                    outgoing.append(Outgoing(message.stamp, "odometry", data))
                else:
                    played.truth.add(message.stamp, message.T)
                    if prepared.drift is not None:
                        T = as_published(prepared.drift.step(message.T))
                        played.odometry.add(message.stamp, T)
                        outgoing.append(Outgoing(message.stamp, "odometry", self._odometry_bytes(message, T)))
        except ReplayError as error:
            played.fault = str(error)
        except KeyboardInterrupt:
            played.fault, played.interrupted = "interrupted: the outputs hold what was replayed until then", True
        return outgoing, played

    @staticmethod
    def _cloud_bytes(message) -> bytes:
        """The bag's own bytes when they are CDR (rosbag2); x, y, z re-encoded otherwise (ROS 1)."""
        if message.cdr:
            return message.raw
        stamp = output_nanoseconds(message.stamp)
        return serialize_message(ROS_MESSAGES.pointcloud2(message.points, ("x", "y", "z"), stamp, message.frame_id))

    @staticmethod
    def _odometry_bytes(message, T: np.ndarray) -> bytes:
        stamp = output_nanoseconds(message.stamp)
        return serialize_message(ROS_MESSAGES.odometry(T, stamp, "odom", message.child_frame_id))

    def play(self, outgoing: list[Outgoing], played: Played, progress) -> Played:
        """Publish at --rate, /clock before each message."""
        publishers = {"points": self.points, "odometry": self.odometry}
        start_wall, start_cpu = time.monotonic(), time.process_time()
        try:
            for item in outgoing:
                due = start_wall + (item.stamp - outgoing[0].stamp) / self.args.rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                played.late_s = max(played.late_s, -delay)
                self.send_clock(item.stamp)
                publishers[item.topic].publish(item.data)
                if item.topic == "points":
                    played.clouds_sent += 1
                    progress.update(1)
                    progress.set_postfix(
                        keyframes=len(getattr(self.recorder.latest("keyframes"), "poses", [])),
                        verified=self.recorder.count("loop_closures"),
                        refresh=False,
                    )
        except KeyboardInterrupt:
            played.fault, played.interrupted = "interrupted: the outputs hold what was replayed until then", True
        played.wall_s, played.cpu_s = time.monotonic() - start_wall, time.process_time() - start_cpu
        return played

    def stats_count(self) -> int:
        return self.recorder.count("stats")

    def node_counts(self) -> dict | None:
        return node_counts(self.recorder.latest("stats"))

    def wait_for_stats(self, timeout: float) -> dict | None:
        """The node's counters before anything is played (a node may have run before): the next ~/stats."""
        seen, deadline = self.stats_count(), time.monotonic() + timeout
        while self.stats_count() == seen and time.monotonic() < deadline:
            time.sleep(0.05)
        return self.node_counts() if self.stats_count() > seen else None

    def settled(self, since: int) -> bool:
        """Done: the last QUIET_REPORTS ~/stats, all received after the first `since`, are the same, with no
        cloud in the node's backlog, no candidate in its queue, and every loop closure it counted received."""
        with self.recorder.lock:
            reports = self.recorder.decoded["stats"][since:][-QUIET_REPORTS:]
            closures = len(self.recorder.decoded["loop_closures"])
        if len(reports) < QUIET_REPORTS:
            return False
        counts = [work_counts(node_counts(report)) for report in reports]
        node = counts[-1]["node"]
        return (
            all(c == counts[0] for c in counts)
            and node.get("backlog_length", 1) == 0
            and node.get("queue_length", 1) == 0
            and node.get("mapping_backlog_length", 0) == 0
            and counts[-1]["counts"].get("verified", 0) <= closures
        )

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=10)
        self.node.destroy_node()
        self.context.try_shutdown()


class Recorder:
    """Subscribes to every output of the node (serialised, as received) and keeps the decoded few."""

    def __init__(self, node, node_name: str):
        self.lock = threading.Lock()
        self.now_ns = 0  # sim time of the latest /clock sent: the record stamp
        self.raw: list[tuple[str, int, bytes]] = []
        self.decoded: dict[str, list] = {
            name: [] for name in ("loop_closures", "overlap_cloud", "path", "stats", "keyframes")
        }
        for name, msgtype in OUTPUT_TYPES.items():
            latched, cls = name in LATCHED, RclpyTypes.type(msgtype)
            qos = QoSProfile(
                depth=1 if latched else 100,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            )
            node.create_subscription(
                cls, topic_name(name, node_name), lambda data, n=name, c=cls: self._on(n, c, data), qos, raw=True
            )

    def _on(self, name: str, cls, data: bytes) -> None:
        with self.lock:
            self.raw.append((name, self.now_ns, bytes(data)))
            if name in self.decoded:
                self.decoded[name].append(deserialize_message(data, cls))

    def latest(self, name: str):
        with self.lock:
            return self.decoded[name][-1] if self.decoded[name] else None

    def count(self, name: str) -> int:
        with self.lock:
            return len(self.decoded[name])


def node_settings(node, node_name: str) -> dict | None:
    """The node's parameter values by name (None when its parameter services do not answer)."""
    client = AsyncParameterClient(node, node_name)
    if not client.wait_for_services(timeout_sec=10.0):
        return None
    names = [spec.name for spec in registrar_specs()] + ["use_sim_time"]
    future = client.get_parameters(names)
    deadline = time.monotonic() + 10.0
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    if not future.done() or future.result() is None:
        return None
    return {name: parameter_value_to_python(value) for name, value in zip(names, future.result().values)}
