"""What the evaluation needs of a replay, independent of where it came from.

A fast replay has the pipeline's LoopEvents and keyframes; a realtime replay only has the node's
LoopClosure messages and ~/path. Both are reduced to these records, so one evaluation serves both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from predator_ros.mapping import LoopEvent, edge_score

LOOP_FIELDS = (
    "source_id",
    "target_id",
    "source_stamp",
    "target_stamp",
    "accepted",
    "reason",
    "source_overlap",
    "target_overlap",
    "num_inliers",
    "inlier_ratio",
    "fitness",
    "rmse",
    "time_s",
    "hypothesis",
)


@dataclass
class LoopRecord:
    """One verified candidate pair as the outputs report it (accepted or rejected)."""

    method: str
    source_id: int
    target_id: int
    source_stamp: float
    target_stamp: float
    T_target_source: np.ndarray  # NaN when the verifier failed
    accepted: bool
    reason: str
    source_overlap: float = float("nan")  # mean predicted overlap; NaN for classical methods
    target_overlap: float = float("nan")
    num_inliers: int = 0
    inlier_ratio: float = float("nan")
    fitness: float = float("nan")
    rmse: float = float("nan")
    time_s: float = float("nan")  # verification wall time of this pair
    hypothesis: str = ""  # prior_free or from_prior (fast replays only)

    @classmethod
    def from_event(cls, event: LoopEvent, method: str) -> LoopRecord:
        return cls(
            method,
            event.source_id,
            event.target_id,
            event.source_stamp,
            event.target_stamp,
            np.asarray(event.T_target_source, dtype=float),
            bool(event.accepted),
            event.reason,
            float(event.source_overlap),
            float(event.target_overlap),
            int(event.num_inliers),
            float(event.inlier_ratio),
            float(event.fitness),
            float(event.rmse),
            float(event.timings.get("total", np.nan)),
            event.hypothesis,
        )

    @property
    def pair(self) -> tuple[int, int]:
        return self.source_id, self.target_id

    @property
    def edge_score(self) -> float:
        return edge_score(self.source_overlap, self.target_overlap, self.fitness)

    def as_dict(self) -> dict:
        values = {name: getattr(self, name) for name in LOOP_FIELDS}
        values["T_target_source"] = self.T_target_source.tolist()
        return values


@dataclass
class KeyframeSet:
    """The keyframes of a run: stamps (N,), odometry and loop-corrected poses (N, 4, 4), and their
    voxelised clouds in the base frame (None where not available, e.g. evicted)."""

    stamps: np.ndarray
    T_odom_base: np.ndarray
    T_map_base: np.ndarray
    clouds: list = field(default_factory=list)
    voxel_size: float = 0.3

    def __len__(self) -> int:
        return len(self.stamps)

    @classmethod
    def from_pipeline(cls, pipeline) -> KeyframeSet:
        stamps, T_map_base = pipeline.path()
        clouds = [None] * len(stamps)
        for keyframe in pipeline.keyframes.stored():
            clouds[keyframe.id] = keyframe.points
        return cls(stamps, pipeline.keyframes.poses.copy(), T_map_base, clouds, pipeline.config.keyframe.voxel_size)
