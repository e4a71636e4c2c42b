"""The ROS side of `replay_bag --realtime` (predator_ros/replay/realtime.py): a node that publishes the bag
into a running registrar with /clock, and records every output topic of the registrar as received,
plus the few messages the replay decodes to evaluate the run, and the registrar's parameters."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2

from predator_ros.bags.reader import ReplayError, UsageError
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.messages.stamps import output_nanoseconds
from predator_ros.messages.topics import LATCHED, OUTPUT_TYPES, topic_name
from predator_ros.node_settings import registrar_specs
from predator_ros.replay.in_process import as_published
from predator_ros.replay.realtime import Played
from predator_ros.ros.conversions import ROS_MESSAGES, RclpyTypes

DISCOVERY_TIMEOUT_S = 30.0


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
                f"start it with: registrar --ros-args -p use_sim_time:=true -p odometry_topic:="
                f"{self.args.odom_topic} -r points:={self.args.points_topic}"
            )
        return node_settings(self.node, "/" + self.args.node_name.strip("/"))

    def send_clock(self, stamp: float) -> None:
        self.recorder.now_ns = output_nanoseconds(stamp)
        self.clock.publish(Clock(clock=ROS_MESSAGES.time(self.recorder.now_ns)))

    def send_odometry(self, stamp: float, T: np.ndarray, frame_id: str, child_frame_id: str) -> None:
        self.odometry.publish(ROS_MESSAGES.odometry(T, output_nanoseconds(stamp), frame_id, child_frame_id))

    def send_cloud(self, message) -> None:
        """The bag's own bytes when they are CDR (rosbag2); re-encoded x, y, z otherwise (ROS 1)."""
        if message.cdr:
            self.points.publish(message.raw)
        else:
            self.points.publish(
                ROS_MESSAGES.pointcloud2(
                    message.points, ("x", "y", "z"), output_nanoseconds(message.stamp), message.frame_id
                )
            )

    def play(self, prepared, voxel_size: float, progress) -> Played:
        """Publish the bag at --rate, /clock before each message; a faulty bag ends it early."""
        played, start_wall, start_bag = Played(), time.monotonic(), None
        try:
            for message in prepared.bag.messages():
                start_bag = message.stamp if start_bag is None else start_bag
                delay = start_wall + (message.stamp - start_bag) / self.args.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                self.send_clock(message.stamp)
                if message.kind == "scan":
                    played.scans += 1
                    if message.points is not None and len(message.points):
                        self.send_cloud(message)
                        played.clouds[round(message.stamp, 6)] = voxel_downsample(message.points, voxel_size)
                    progress.update(1)
                    progress.set_postfix(
                        keyframes=len(getattr(self.recorder.latest("keyframes"), "poses", [])),
                        verified=self.recorder.count("loop_closures"),
                        refresh=False,
                    )
                elif message.kind == "odometry":
                    played.odometry.add(message.stamp, message.T)
                    if message.cdr:
                        self.odometry.publish(message.raw)
                    else:
                        self.send_odometry(message.stamp, message.T, "odom", message.child_frame_id)
                else:
                    played.truth.add(message.stamp, message.T)
                    if prepared.drift is not None:
                        T = as_published(prepared.drift.step(message.T))
                        played.odometry.add(message.stamp, T)
                        self.send_odometry(message.stamp, T, "odom", message.child_frame_id)
        except ReplayError as error:
            played.fault = str(error)
        except KeyboardInterrupt:
            played.fault, played.interrupted = "interrupted: the outputs hold what was replayed until then", True
        return played

    def caught_up(self, scans_sent: int) -> bool:
        stats = self.recorder.latest("stats")
        if stats is None:
            return False
        values = json.loads(stats.data)
        node = values.get("node", {})
        # Every cloud taken in (processed, refused or shed by the node's backlog), none waiting.
        return (
            node.get("clouds_taken", 0) >= scans_sent
            and node.get("backlog_length", 1) == 0
            and node.get("queue_length", 1) == 0
            and values["counts"].get("verified", 0) == self.recorder.count("loop_closures")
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
