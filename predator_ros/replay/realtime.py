"""`replay_bag --realtime`: play a bag into a running `registrar` over DDS and record what it publishes.

The bag's clouds (and odometry: the bag's own, or the ground truth with simulated drift) go out on
--points-topic / --odom-topic at --rate times bag speed, each preceded by /clock at its stamp, so a
node with use_sim_time stamps its outputs in bag time. Every output topic of the node is recorded
into the output bag as received. After the bag, the replay waits until the node's ~/stats say it
took in every cloud and verified every candidate (or --drain-timeout passes), then evaluates and
plots from the node's own messages, with the node's own parameters (fetched from it).
Start the node with, e.g.:
  registrar --ros-args -p use_sim_time:=true -p odometry_topic:=/odom -r points:=/points
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from predator_ros.evaluation import Trajectory
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping import MappingConfig
from predator_ros.bags.reader import ReplayError, UsageError
from predator_ros.bags.writer import OUTPUT_TYPES
from predator_ros.replay.in_process import as_published, ns
from predator_ros.replay.recorder import Recorder, keyframe_set, loop_record, node_settings, overlap_pairs
from predator_ros.replay.session import RunResult, finish, header, output_bag, prepare, progress_bar

DISCOVERY_TIMEOUT_S = 30.0
SETTLE_S = 1.5  # after the node caught up: time for its last ~/path (publish_period_s) to arrive


@dataclass
class Played:
    """What went out: odometry poses as published, ground truth, voxelised clouds by stamp, and a fault."""

    odometry: Trajectory = field(default_factory=Trajectory)
    truth: Trajectory = field(default_factory=Trajectory)
    clouds: dict = field(default_factory=dict)
    scans: int = 0
    fault: str | None = None
    interrupted: bool = False


class RealtimePlayer:
    def __init__(self, args):
        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import PointCloud2

        self.args, self.Odometry, self.PointCloud2, self.Clock = args, Odometry, PointCloud2, Clock
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("replay_bag", context=self.context)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.clock = self.node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        self.points = self.node.create_publisher(PointCloud2, args.points_topic, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.odometry = self.node.create_publisher(Odometry, args.odom_topic, reliable)
        self.recorder = Recorder(self.node, "/" + args.node_name.strip("/"))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def wait_for_node(self) -> dict | None:
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while self.points.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.points.get_subscription_count() == 0:
            raise UsageError(f"no registrar listens on {self.args.points_topic} (waited {DISCOVERY_TIMEOUT_S:.0f} s); "
                             f"start it with: registrar --ros-args -p use_sim_time:=true -p odometry_topic:="
                             f"{self.args.odom_topic} -r points:={self.args.points_topic}")
        return node_settings(self.node, "/" + self.args.node_name.strip("/"))

    def send_clock(self, stamp: float) -> None:
        from builtin_interfaces.msg import Time

        sec = int(stamp)
        self.recorder.now_ns = ns(stamp)
        self.clock.publish(self.Clock(clock=Time(sec=sec, nanosec=min(int(round((stamp - sec) * 1e9)), 999_999_999))))

    def send_odometry(self, stamp: float, T: np.ndarray, frame_id: str, child_frame_id: str) -> None:
        from predator_ros.ros.conversions import matrix_to_pose, seconds_to_time

        msg = self.Odometry(child_frame_id=child_frame_id)
        msg.header.stamp, msg.header.frame_id = seconds_to_time(stamp), frame_id
        msg.pose.pose = matrix_to_pose(T)
        self.odometry.publish(msg)

    def send_cloud(self, message) -> None:
        """The bag's own bytes when they are CDR (rosbag2); re-encoded x, y, z otherwise (ROS 1)."""
        from predator_ros.ros.conversions import array_to_pointcloud2, seconds_to_time

        if message.cdr:
            self.points.publish(message.raw)
        else:
            self.points.publish(array_to_pointcloud2(message.points, message.frame_id, seconds_to_time(message.stamp)))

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
                    progress.set_postfix(keyframes=len(getattr(self.recorder.latest("keyframes"), "poses", [])),
                                         verified=self.recorder.count("loop_closures"), refresh=False)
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
        return (node.get("clouds_taken", 0) >= scans_sent and node.get("backlog_length", 1) == 0 and
                node.get("queue_length", 1) == 0 and
                values["counts"].get("verified", 0) == self.recorder.count("loop_closures"))

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=10)
        self.node.destroy_node()
        self.context.try_shutdown()


def run_realtime(args, config: MappingConfig) -> RunResult:
    from predator_ros.ros.parameters import mapping_config

    if args.compare:
        raise UsageError("--compare needs --fast: in --realtime the node verifies with its one method")
    started = time.perf_counter()
    prepared = prepare(args, config)
    player = outputs = None
    try:
        player = RealtimePlayer(args)
        settings = player.wait_for_node()
        if settings is not None:
            args.method = settings["verification.method"]
            prepared.config = mapping_config({k: v for k, v in settings.items() if k != "use_sim_time"})
        voxel = prepared.config.keyframe.voxel_size
        with progress_bar(args, prepared.bag.scan_count, f"{args.method}, realtime x{args.rate:g}") as progress:
            played = player.play(prepared, voxel, progress)
        deadline = time.monotonic() + args.drain_timeout
        while not player.caught_up(played.scans) and time.monotonic() < deadline:
            time.sleep(0.1)
        if not player.caught_up(played.scans) and played.fault is None:
            played.fault = (f"the node did not catch up within --drain-timeout {args.drain_timeout:g} s (its "
                            "~/stats say clouds or candidates are pending): the outputs are incomplete")
        time.sleep(SETTLE_S)
        outputs = output_bag(args)
        with player.recorder.lock:
            for name, stamp, data in player.recorder.raw:
                outputs.write_raw(name, stamp, data, OUTPUT_TYPES.get(name))
            decoded = {name: list(values) for name, values in player.recorder.decoded.items()}
    finally:
        if outputs is not None:
            outputs.close()
        if player is not None:
            player.close()
        prepared.bag.close()
    records = [loop_record(msg, args.method) for msg in decoded["loop_closures"]]
    stats = json.loads(decoded["stats"][-1].data) if decoded["stats"] else \
        {"counts": {}, "rejected": {}, "dropped": {}, "evictions": {}, "timings": {}}
    inputs = {"keyframes": keyframe_set(decoded["path"][-1] if decoded["path"] else None, played.odometry,
                                      played.clouds, voxel),
              "loops": records, "comparison": {}, "ground_truth": played.truth,
              "pairs": overlap_pairs(decoded["loop_closures"], decoded["overlap_cloud"], records)}
    head = header(args, prepared, "realtime")
    head["node"] = {"name": args.node_name, "parameters": settings, "rate": args.rate}
    missing = played.scans - len(played.clouds)
    skipped = {"not published (no finite points)": missing} if missing else {}
    return finish(args, head, started, played.scans, skipped, played.fault, played.interrupted, stats, {}, inputs)
