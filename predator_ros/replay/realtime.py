"""`replay_bag --realtime`: play a bag into a running `registrar` over DDS and record what it publishes.

The bag is decoded and its messages serialised first; then its clouds (and odometry: the bag's own, or the
ground truth with simulated drift) go out on --points-topic / --odom-topic at --rate times bag speed, each
preceded by /clock at its stamp, so a node with use_sim_time stamps its outputs in bag time. Every output
topic of the node is recorded into the output bag as received. After the bag, the replay waits until the
node is done: its ~/stats stop changing (QUIET_REPORTS in a row) with nothing in its backlog or queue, or
--drain-timeout passes (then it says what was still pending). It evaluates and plots from the node's own
messages, with the node's own parameters (fetched from it), and reports the clouds sent against those the
node's ~/stats counted (summary.json `realtime`, and a line under the table): clouds lost on the way, shed
by the node's backlog, unusable, processed.
Start the node with, e.g.:
  registrar --ros-args -p use_sim_time:=true -p reliability:=reliable -p odometry_topic:=/odom -r points:=/points
(best-effort, the node's default, loses large clouds on the way: the report counts them)
"""

from __future__ import annotations

import json
import time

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
UNUSABLE = ("malformed", "no_finite_points", "bad_stamp")  # the node's rejected_inputs reasons for a cloud


def run_realtime(args, config: MappingConfig) -> RunResult:
    from predator_ros.node_settings import mapping_config
    from predator_ros.ros.replay_player import QUIET_REPORTS, RealtimePlayer

    if args.compare:
        raise UsageError("--compare needs --fast: in --realtime the node verifies with its one method")
    started = time.perf_counter()
    prepared = prepare(args, config)
    player = outputs = None
    try:
        player = RealtimePlayer(args)
        settings = player.wait_for_node()
        report_period = 5.0
        if settings is not None:
            args.method = settings["verification.method"]
            report_period = settings.get("report_period_s", report_period)
            prepared.config = mapping_config({k: v for k, v in settings.items() if k != "use_sim_time"})
        voxel = prepared.config.keyframe.voxel_size
        with progress_bar(args, prepared.bag.scan_count, f"{args.method}, decoding") as progress:
            outgoing, played = player.load(prepared, voxel, progress)
        before = player.wait_for_stats(2 * report_period + 1.0)  # the node may have taken clouds before
        before_s = time.monotonic()
        with progress_bar(args, len(played.clouds), f"{args.method}, realtime x{args.rate:g}") as progress:
            player.play(outgoing, played, progress)
        at_end = player.wait_for_stats(2 * report_period + 1.0)  # the node's CPU until the bag's end
        cpu = cpu_during_bag(before, at_end, time.monotonic() - before_s, played.cpu_s)
        since, deadline = player.stats_count(), time.monotonic() + args.drain_timeout
        while not player.settled(since) and time.monotonic() < deadline:
            time.sleep(0.1)
        after = player.node_counts()
        if not player.settled(since) and played.fault is None:
            played.fault = drain_fault(
                args.drain_timeout, after, player.stats_count() - since, QUIET_REPORTS, report_period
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
        else {"counts": {}, "rejected": {}, "dropped": {}, "evictions": {}, "odometry_breaks": {}, "timings": {}}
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
    bag_s = outgoing[-1].stamp - outgoing[0].stamp if outgoing else 0.0
    head["realtime"] = delivery(played, before, after, bag_s, args.rate) | {"cpu_during_bag": cpu}
    missing = played.scans - len(played.clouds)
    skipped = {"not published (no finite points)": missing} if missing else {}
    result = finish(args, head, started, played.scans, skipped, played.fault, played.interrupted, stats, {}, inputs)
    result.table += "\n" + delivery_line(head["realtime"])
    return result


def drain_fault(timeout: float, node: dict | None, reports: int, needed: int, report_period: float) -> str:
    """What was still pending when --drain-timeout ran out; `reports`: ~/stats received after the bag, and how
    many unchanged ones in a row say the node is done."""
    if node is None or reports < needed:
        return (
            f"only {reports} ~/stats came from the node within --drain-timeout {timeout:g} s after the bag (it "
            f"reports every {report_period:g} s; {needed} unchanged ones say it is done): the outputs may be incomplete"
        )
    pending, counts = node["node"], node["counts"]
    return (
        f"the node was still working when --drain-timeout {timeout:g} s ran out ({pending.get('backlog_length')} "
        f"clouds in its backlog, {pending.get('queue_length')} candidates in its queue, {counts.get('verified', 0)} "
        "verified so far, or its ~/stats still changing): the outputs are incomplete"
    )


def delivery(played, before: dict | None, after: dict | None, bag_s: float, rate: float) -> dict:
    """Clouds sent against what the node's ~/stats counted over the replay (its counters less those before)."""
    result = {
        "clouds_sent": played.clouds_sent,
        "bag_s": bag_s,
        "rate": rate,
        "play_wall_s": played.wall_s,
        "max_late_s": played.late_s,
        "node_counted_before": before is not None,
    }
    if after is None:
        return result | {"clouds_reached_node": None}

    def counted(stats: dict | None, *path: str) -> int:
        for key in path:
            stats = (stats or {}).get(key, {})
        return stats or 0

    def grown(*path: str) -> int:  # over the replay: a node may have counted clouds before it
        return int(counted(after, "node", *path) - counted(before, "node", *path))

    reached = grown("clouds_taken")
    return result | {
        "clouds_reached_node": reached,
        "clouds_lost": played.clouds_sent - reached,
        "clouds_shed": grown("clouds_shed"),
        "clouds_unusable": sum(grown("rejected_inputs", reason) for reason in UNUSABLE),
        "clouds_processed": grown("clouds_received"),
    }


def cpu_during_bag(before: dict | None, at_end: dict | None, window_s: float, player_s: float) -> dict | None:
    """CPU seconds of the node, of its child processes and of the player while the bag played: the node's between
    its ~/stats before the bag and its first after it, `window_s` apart (a report period more than the bag at
    most); None when its ~/stats do not carry its CPU."""
    cpu = [((stats or {}).get("node") or {}).get("cpu_s") for stats in (before, at_end)]
    if not all(cpu):
        return None
    return {
        "window_s": window_s,
        "node_s": cpu[1]["own"] - cpu[0]["own"],
        "children_s": cpu[1]["children"] - cpu[0]["children"],
        "player_s": player_s,
    }


def delivery_line(realtime: dict) -> str:
    line = (
        f"realtime: {realtime['clouds_sent']} clouds sent in {realtime['play_wall_s']:.1f} s (the bag's "
        f"{realtime['bag_s']:.1f} s at --rate {realtime['rate']:g}: {realtime['bag_s'] / realtime['rate']:.1f} s), "
    )
    if realtime["clouds_reached_node"] is None:
        return line + "the node's ~/stats did not say how many it received"
    line += (
        f"{realtime['clouds_reached_node']} reached the node, {realtime['clouds_shed']} shed by its backlog, "
        f"{realtime['clouds_unusable']} unusable, {realtime['clouds_processed']} processed"
    )
    if realtime["clouds_lost"]:
        line += f"; {realtime['clouds_lost']} LOST between the player and the node"
    if not realtime["node_counted_before"]:
        line += " (no ~/stats before the bag: counted from a fresh node)"
    return line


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
