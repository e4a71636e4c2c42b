"""The per-bag stage of a batch: one bag replayed as `replay_bag --fast` does, reduced to what the
cross-bag stages need.

Each bag runs its own LoopClosurePipeline through FastReplay (odometry, keyframes, place-recognition
and radius candidates, their verification and the bag's own pose graph), without an output bag. What
comes back is small and self-contained: the keyframes (clouds, no encodings), their odometry poses,
the bag's accepted loops, and each keyframe's place-recognition query handle, computed by the
pipeline's own PlaceRecognition over the same keyframes in the same order.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from predator_ros.batch.settings import BatchSettings
from predator_ros.evaluation import LoopRecord
from predator_ros.mapping import Keyframe, LoopClosurePipeline
from predator_ros.mapping.config import LoopConfig
from predator_ros.mapping.place_recognition import PlaceRecognition


@dataclass
class Session:
    index: int  # the bag's place in the batch
    bag: str
    poses: np.ndarray  # T_odom_base of every keyframe (N, 4, 4), in the bag's own odometry frame
    edges: list[np.ndarray | None]  # per keyframe: T_previous_current of its pose-graph edge (None: odometry)
    matched: list[bool]  # per keyframe: whether scan matching measured that edge
    stamps: np.ndarray  # (N,)
    keyframes: list[Keyframe]  # those still holding their cloud, encodings dropped
    handles: dict[int, np.ndarray] = field(repr=False)  # keyframe id -> place-recognition query handle
    loops: list[LoopRecord] = field(repr=False)  # verified within the bag, in verification order
    kept: set[tuple[int, int]] = field(repr=False)  # (source, target) of the loops its pose graph kept at the end
    scans: int = 0
    skipped: dict = field(default_factory=dict)
    fault: str | None = None
    seconds: float = 0.0

    @property
    def keyframe_count(self) -> int:
        return len(self.poses)


def replay_session(index: int, bag: str | Path, settings: BatchSettings) -> Session:
    """Replay one bag in this process (a Ray task, or a plain call in the serial run)."""
    from predator_ros.bags.reader import ReplayError
    from predator_ros.batch.verification import for_settings
    from predator_ros.replay.in_process import FastReplay
    from predator_ros.replay.session import prepare

    started = time.perf_counter()
    prepared = prepare(settings.replay_args(Path(bag)), settings.config)
    fault = None
    try:
        pipeline = LoopClosurePipeline(prepared.config, **for_settings(settings).pipeline_arguments())
        replay = FastReplay(prepared.bag, pipeline, settings.method, None, prepared.drift)
        try:
            replay.run()
        except ReplayError as error:  # what came before the fault is kept, as replay_bag does
            fault = str(error)
        replay.finish()
    finally:
        prepared.bag.close()
    keyframes = [dataclasses.replace(k, encoding=None) for k in pipeline.keyframes.stored() if k.points is not None]
    return Session(
        index,
        str(bag),
        pipeline.keyframes.poses.copy(),
        [pipeline.pose_graph.edge(i) if pipeline.pose_graph else None for i in range(pipeline.keyframes.next_id)],
        [bool(pipeline.pose_graph and pipeline.pose_graph.edge_matched(i)) for i in range(pipeline.keyframes.next_id)],
        pipeline.keyframes.stamps.copy(),
        keyframes,
        query_handles(keyframes, prepared.config.loop),
        replay.loops,
        {(loop.source_id, loop.target_id) for loop in pipeline.loops},
        replay.scans_read,
        dict(replay.skipped),
        fault,
        time.perf_counter() - started,
    )


def query_handles(keyframes: list[Keyframe], loop: LoopConfig) -> dict[int, np.ndarray]:
    """Each keyframe's Scan Context handle over its local map (the keyframes before it), whatever the bag's own
    loop.place_recognition: map_closures cannot describe a cloud without inserting it into its database."""
    places = PlaceRecognition("scan_context", loop.place_recognition_local_map, max(len(keyframes), 1))
    return {k.id: places.describe(k.id, k.T_odom_base, k.points) for k in keyframes}
