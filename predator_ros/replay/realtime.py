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
import time
from dataclasses import dataclass, field

import numpy as np

from predator_ros.bags.reader import UsageError
from predator_ros.evaluation import KeyframeSet, LoopRecord, Trajectory
from predator_ros.mapping import MappingConfig
from predator_ros.messages.decode import pointcloud2_to_array, pose_to_matrix, transform_to_matrix
from predator_ros.messages.display import OVERLAP_FIELDS
from predator_ros.messages.stamps import time_to_seconds
from predator_ros.messages.topics import OUTPUT_TYPES
from predator_ros.replay.session import RunResult, finish, header, output_bag, prepare, progress_bar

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


def run_realtime(args, config: MappingConfig) -> RunResult:
    from predator_ros.node_settings import mapping_config
    from predator_ros.ros.replay_player import RealtimePlayer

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
            played.fault = (
                f"the node did not catch up within --drain-timeout {args.drain_timeout:g} s (its "
                "~/stats say clouds or candidates are pending): the outputs are incomplete"
            )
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
    stats = (
        json.loads(decoded["stats"][-1].data)
        if decoded["stats"]
        else {"counts": {}, "rejected": {}, "dropped": {}, "evictions": {}, "timings": {}}
    )
    keyframes = keyframe_set(decoded["path"][-1] if decoded["path"] else None, played.odometry, played.clouds, voxel)
    inputs = {
        "keyframes": keyframes,
        "loops": records,
        "comparison": {},
        "T_world_base": played.truth.poses_at(keyframes.stamps).reshape(-1, 4, 4),
        "pairs": overlap_pairs(decoded["overlap_cloud"], records),
    }
    head = header(args, prepared, "realtime")
    head["node"] = {"name": args.node_name, "parameters": settings, "rate": args.rate}
    missing = played.scans - len(played.clouds)
    skipped = {"not published (no finite points)": missing} if missing else {}
    return finish(args, head, started, played.scans, skipped, played.fault, played.interrupted, stats, {}, inputs)


def loop_record(msg, method: str) -> LoopRecord:

    return LoopRecord(
        method,
        msg.source_id,
        msg.target_id,
        time_to_seconds(msg.source_stamp),
        time_to_seconds(msg.target_stamp),
        transform_to_matrix(msg.t_target_source),
        msg.accepted,
        msg.reason or "accepted",
        msg.source_overlap,
        msg.target_overlap,
        msg.inlier_count,
        msg.inlier_ratio,
        msg.fitness,
        msg.rmse,
    )


def overlap_pairs(clouds: list, records: list[LoopRecord]) -> dict:
    """Overlap clouds of the accepted loops: the node publishes one per loop closure (records, in order)
    that has a result, stamped with the target keyframe's stamp."""
    pairs, queue = {}, list(clouds)
    for record in records:
        if "verification failed" in record.reason or "not a finite" in record.reason or not queue:
            continue
        cloud = queue.pop(0)
        if record.accepted and abs(time_to_seconds(cloud.header.stamp) - record.target_stamp) < 1e-6:
            pairs[record.pair] = pointcloud2_to_array(cloud, OVERLAP_FIELDS, drop_nonfinite=False)
    return pairs


def keyframe_set(path_msg, odometry: Trajectory, clouds: dict, voxel_size: float) -> KeyframeSet:

    poses = path_msg.poses if path_msg is not None else []
    stamps = np.array([time_to_seconds(p.header.stamp) for p in poses])
    T_map_base = np.array([pose_to_matrix(p.pose) for p in poses]).reshape(-1, 4, 4)
    return KeyframeSet(
        stamps,
        odometry.poses_at(stamps).reshape(-1, 4, 4),
        T_map_base,
        [clouds.get(round(s, 6)) for s in stamps],
        voxel_size,
    )
