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

import numpy as np

from predator_ros.evaluation import KeyframeSet, LoopRecord, Trajectory
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping import MappingConfig
from predator_ros.ros.bag_input import ReplayError, UsageError
from predator_ros.ros.bag_outputs import OUTPUT_TYPES, OVERLAP_FIELDS
from predator_ros.ros.replay_fast import as_published, ns
from predator_ros.ros.replay_session import RunResult, finish, header, output_bag, prepare, progress_bar

DISCOVERY_TIMEOUT_S = 30.0
SETTLE_S = 1.5  # after the node caught up: time for its last ~/path (publish_period_s) to arrive


class Recorder:
    """Subscribes to every output of the node (serialised, as received) and keeps the decoded few."""

    def __init__(self, node, node_name: str):
        from geometry_msgs.msg import PoseArray
        from nav_msgs.msg import Path
        from predator_ros_interfaces.msg import LoopClosure
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.serialization import deserialize_message
        from sensor_msgs.msg import PointCloud2
        from std_msgs.msg import String
        from tf2_msgs.msg import TFMessage
        from visualization_msgs.msg import MarkerArray

        classes = {"loop_closures": LoopClosure, "overlap_cloud": PointCloud2, "loop_markers": MarkerArray,
                   "keyframes": PoseArray, "path": Path, "stats": String, "tf": TFMessage}
        self.deserialize = deserialize_message
        self.lock = threading.Lock()
        self.now_ns = 0  # sim time of the latest /clock sent: the record stamp
        self.raw: list[tuple[str, int, bytes]] = []
        self.decoded: dict[str, list] = {name: [] for name in ("loop_closures", "overlap_cloud", "path", "stats",
                                                               "keyframes")}
        for name, cls in classes.items():
            latched = name in ("loop_markers", "keyframes", "path")
            qos = QoSProfile(depth=1 if latched else 100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            topic = "/tf" if name == "tf" else f"{node_name}/{name}"
            node.create_subscription(cls, topic, lambda data, n=name, c=cls: self._on(n, c, data), qos, raw=True)

    def _on(self, name: str, cls, data: bytes) -> None:
        with self.lock:
            self.raw.append((name, self.now_ns, bytes(data)))
            if name in self.decoded:
                self.decoded[name].append(self.deserialize(data, cls))

    def latest(self, name: str):
        with self.lock:
            return self.decoded[name][-1] if self.decoded[name] else None

    def count(self, name: str) -> int:
        with self.lock:
            return len(self.decoded[name])


def node_settings(node, node_name: str) -> dict | None:
    """The node's parameter values by name (None when its parameter services do not answer)."""
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    from predator_ros.ros.parameters import registrar_specs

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

    def caught_up(self, scans_sent: int) -> bool:
        stats = self.recorder.latest("stats")
        if stats is None:
            return False
        values = json.loads(stats.data)
        node = values.get("node", {})
        taken = node.get("clouds_received", 0) + sum(node.get("clouds_rejected", {}).values())
        return (taken >= scans_sent and node.get("queue_length", 1) == 0 and
                values["counts"].get("verified", 0) == self.recorder.count("loop_closures"))

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=10)
        self.node.destroy_node()
        self.context.try_shutdown()


def _loop_record(msg, method: str) -> LoopRecord:
    from predator_ros.ros.conversions import time_to_seconds, transform_to_matrix

    return LoopRecord(method, msg.source_id, msg.target_id, time_to_seconds(msg.source_stamp),
                      time_to_seconds(msg.target_stamp), transform_to_matrix(msg.t_target_source), msg.accepted,
                      msg.reason or "accepted", msg.source_overlap, msg.target_overlap, msg.inlier_count,
                      msg.inlier_ratio, msg.fitness, msg.rmse)


def _pairs(closures: list, clouds: list, records: list[LoopRecord]) -> dict:
    """Overlap clouds of the accepted loops: the node publishes one per closure that has a result,
    in the same order, stamped with the target keyframe's stamp."""
    from predator_ros.ros.conversions import pointcloud2_to_array, time_to_seconds

    pairs, queue = {}, list(clouds)
    for msg, record in zip(closures, records):
        if "verification failed" in record.reason or "not a finite" in record.reason or not queue:
            continue
        cloud = queue.pop(0)
        if record.accepted and abs(time_to_seconds(cloud.header.stamp) - record.target_stamp) < 1e-6:
            pairs[record.pair] = pointcloud2_to_array(cloud, OVERLAP_FIELDS, drop_nonfinite=False)
    return pairs


def _keyframes(path_msg, odometry: Trajectory, clouds: dict, voxel_size: float) -> KeyframeSet:
    from predator_ros.ros.conversions import pose_to_matrix, time_to_seconds

    poses = path_msg.poses if path_msg is not None else []
    stamps = np.array([time_to_seconds(p.header.stamp) for p in poses])
    T_map_base = np.array([pose_to_matrix(p.pose) for p in poses]).reshape(-1, 4, 4)
    return KeyframeSet(stamps, odometry.poses_at(stamps).reshape(-1, 4, 4), T_map_base,
                       [clouds.get(round(s, 6)) for s in stamps], voxel_size)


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
        published, truth, clouds, scans, fault, interrupted = Trajectory(), Trajectory(), {}, 0, None, False
        voxel = prepared.config.keyframe.voxel_size
        with progress_bar(args, prepared.bag.scan_count, f"{args.method}, realtime x{args.rate:g}") as progress:
            start_wall, start_bag = time.monotonic(), None
            try:
                for message in prepared.bag.messages():
                    start_bag = message.stamp if start_bag is None else start_bag
                    delay = start_wall + (message.stamp - start_bag) / args.rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    player.send_clock(message.stamp)
                    if message.kind == "scan":
                        scans += 1
                        if message.points is not None and len(message.points):
                            player.send_cloud(message)
                            clouds[round(message.stamp, 6)] = voxel_downsample(message.points, voxel)
                        progress.update(1)
                        progress.set_postfix(keyframes=len(getattr(player.recorder.latest("keyframes"), "poses", [])),
                                             verified=player.recorder.count("loop_closures"), refresh=False)
                    elif message.kind == "odometry":
                        published.add(message.stamp, message.T)
                        if message.cdr:
                            player.odometry.publish(message.raw)
                        else:
                            player.send_odometry(message.stamp, message.T, "odom", message.child_frame_id)
                    else:
                        truth.add(message.stamp, message.T)
                        if prepared.drift is not None:
                            T = as_published(prepared.drift.step(message.T))
                            published.add(message.stamp, T)
                            player.send_odometry(message.stamp, T, "odom", message.child_frame_id)
            except ReplayError as error:
                fault = str(error)
            except KeyboardInterrupt:
                fault, interrupted = "interrupted: the outputs hold what was replayed until then", True
        deadline = time.monotonic() + args.drain_timeout
        while not player.caught_up(scans) and time.monotonic() < deadline:
            time.sleep(0.1)
        if not player.caught_up(scans) and fault is None:
            fault = (f"the node did not catch up within --drain-timeout {args.drain_timeout:g} s "
                     "(its ~/stats say clouds or candidates are pending): the outputs are incomplete")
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
    records = [_loop_record(msg, args.method) for msg in decoded["loop_closures"]]
    stats = json.loads(decoded["stats"][-1].data) if decoded["stats"] else \
        {"counts": {}, "rejected": {}, "dropped": {}, "evictions": {}, "timings": {}}
    inputs = {"keyframes": _keyframes(decoded["path"][-1] if decoded["path"] else None, published, clouds, voxel),
              "loops": records, "comparison": {}, "ground_truth": truth,
              "loop_config": prepared.config.loop, "pairs": _pairs(decoded["loop_closures"], decoded["overlap_cloud"],
                                                                   records)}
    head = header(args, prepared, "realtime")
    head["node"] = {"name": args.node_name, "parameters": settings, "rate": args.rate}
    skipped = {"not published (no finite points)": scans - len(clouds)} if scans > len(clouds) else {}
    return finish(args, head, started, scans, skipped, fault, interrupted, stats, {}, inputs)
