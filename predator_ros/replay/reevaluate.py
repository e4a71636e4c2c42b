"""Judge a finished replay again against its bag's ground truth, without replaying it: the keyframes
come from the run's output bag (its last ~/path), their clouds from the bag, the verified pairs
from summary.json. For when the evaluation's definitions change (evaluation/loops.py); the ATE,
which needs the run's odometry, is kept as it was."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from predator_ros.bags.reader import BagInput
from predator_ros.bags.recovery import mcap_files
from predator_ros.bags.typestore import kilted_typestore
from predator_ros.evaluation import LoopRecord, Trajectory
from predator_ros.evaluation.records import KeyframeSet
from predator_ros.evaluation.summary import evaluate, jsonable
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.messages.decode import pose_to_matrix
from predator_ros.messages.stamps import time_to_seconds


def keyframe_path(output_bag: Path) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, T_map_base) of the last ~/path message of a replay's output bag."""
    output_bag = Path(output_bag)
    complete = (output_bag / "metadata.yaml").is_file()  # else its MCAP files, as replay_bag reads such bags
    with AnyReader(
        [output_bag] if complete else mcap_files(output_bag), default_typestore=kilted_typestore()
    ) as reader:
        paths = [c for c in reader.connections if c.topic.endswith("/path")]
        last = None
        for connection, _, raw in reader.messages(connections=paths):
            last = reader.deserialize(raw, connection.msgtype)
    poses = [] if last is None else last.poses
    return (
        np.array([time_to_seconds(p.header.stamp) for p in poses]),
        np.array([pose_to_matrix(p.pose) for p in poses]).reshape(-1, 4, 4),
    )


def _matrix(values) -> np.ndarray:
    """A 4x4 of summary.json (NaN, for a failed verification, is stored as null)."""
    return (
        np.array([[np.nan if v is None else v for v in row] for row in values], dtype=float)
        if values is not None
        else np.full((4, 4), np.nan)
    )


def reevaluate(run: Path, bag: Path) -> dict:
    """Re-judge run/summary.json against `bag`; writes the updated summary back and returns it."""
    summary = json.loads((Path(run) / "summary.json").read_text())
    stamps, T_map_base = keyframe_path(Path(run) / "replay")
    wanted, clouds, truth = {round(s, 6) for s in stamps}, {}, Trajectory()
    voxel = summary["config"]["keyframe"]["voxel_size"]
    source = BagInput(bag)
    try:
        for message in source.messages():
            if message.kind == "scan" and round(message.stamp, 6) in wanted and message.points is not None:
                clouds[round(message.stamp, 6)] = voxel_downsample(message.points, voxel)
            elif message.kind == "ground_truth":
                truth.add(message.stamp, message.T)
    finally:
        source.close()
    keyframes = KeyframeSet(stamps, T_map_base, T_map_base, [clouds.get(round(s, 6)) for s in stamps], voxel)
    records = [
        LoopRecord(
            summary["method"],
            loop["source_id"],
            loop["target_id"],
            loop["source_stamp"],
            loop["target_stamp"],
            _matrix(loop["T_target_source"]),
            loop["accepted"],
            loop["reason"],
        )
        for loop in summary["loops"]
    ]
    T_world_base = truth.poses_at(stamps).reshape(-1, 4, 4)
    if summary.get("prior_map"):  # the bag's truth is the new session's only; its loops are those within it
        T_world_base[: summary["prior_map"]["sessions"][-1]] = np.nan
    fresh = evaluate(keyframes, {summary["method"]: records}, T_world_base).as_dict()
    fresh["ate"] = summary["evaluation"]["ate"]  # needs the run's odometry, which the output bag does not hold
    fresh["methods"][summary["method"]].update(
        {
            k: v
            for k, v in summary["evaluation"]["methods"][summary["method"]].items()
            if k in ("median_time_s", "total_time_s")
        }
    )
    summary["evaluation"] = jsonable(fresh)
    (Path(run) / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary
