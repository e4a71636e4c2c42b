"""Keyframes: the scans kept for loop closure, selected by motion and bounded in memory.

Memory is freed in three tiers, oldest first: cached encodings (largest, and cheap to recompute
from the cloud), then clouds (a keyframe without a cloud can no longer be verified), then the
keyframe record itself. The pose trajectory of every keyframe ever made stays (a few hundred
bytes each) for the pose graph and for saving. Every eviction is returned and counted.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.config import KeyframeConfig


@dataclass
class Keyframe:
    id: int  # 0-based, in creation order
    stamp: float  # scan time (s)
    T_odom_base: np.ndarray = field(repr=False)  # 4x4 odometry pose of the scan
    travelled: float  # path length along the keyframes from keyframe 0 (m)
    points: np.ndarray | None = field(repr=False)  # voxelised cloud in the base frame, None once evicted
    encoding: Any = field(default=None, repr=False)  # opaque verifier cache (e.g. a PREDATOR encoding)
    metadata: dict = field(default_factory=dict)


class Eviction(NamedTuple):
    keyframe_id: int
    what: str  # "encoding", "cloud" or "keyframe"


class Lookup(NamedTuple):
    """A keyframe, or why there is none: lookups never raise for unknown or evicted ids."""

    keyframe: Keyframe | None
    reason: str  # "" when found

    @property
    def ok(self) -> bool:
        return self.keyframe is not None


class KeyframeBuffer:
    def __init__(self, config: KeyframeConfig):
        self.config = config
        self._keyframes: dict[int, Keyframe] = {}  # insertion order == id order
        self._with_cloud: list[int] = []  # ids holding a cloud, oldest first
        self._with_encoding: list[int] = []  # ids holding an encoding, oldest first
        # Trajectory of all keyframes ever made, indexed by id; grown by doubling so adding is O(1).
        self._count = 0
        self._stamps, self._poses, self._travelled = np.zeros(64), np.zeros((64, 4, 4)), np.zeros(64)
        self.evictions: Counter[str] = Counter()

    def __len__(self) -> int:
        return len(self._keyframes)

    @property
    def next_id(self) -> int:
        return self._count

    @property
    def stamps(self) -> np.ndarray:
        return self._stamps[: self._count]

    @property
    def poses(self) -> np.ndarray:
        """T_odom_base of every keyframe, (N, 4, 4)."""
        return self._poses[: self._count]

    @property
    def travelled(self) -> np.ndarray:
        return self._travelled[: self._count]

    def should_add(self, T_odom_base: np.ndarray, widening: float = 1.0) -> bool:
        """True for the first scan and whenever the motion since the last keyframe exceeds a threshold (distance and
        angle_deg, times `widening`)."""
        if self.next_id == 0:
            return True
        motion = invert(self.poses[-1]) @ T_odom_base
        return bool(
            np.linalg.norm(motion[:3, 3]) >= widening * self.config.distance
            or rotation_angle_deg(motion[:3, :3]) >= widening * self.config.angle_deg
        )

    def add(
        self,
        stamp: float,
        T_odom_base: np.ndarray,
        points: np.ndarray,
        metadata: dict | None = None,
        *,
        voxelise: bool = True,
    ) -> tuple[Keyframe, list[Eviction]]:
        """Store a keyframe (voxelising its cloud unless told it already is); return it and what was evicted."""
        T_odom_base = np.asarray(T_odom_base, dtype=float)
        step = 0.0 if self.next_id == 0 else float(np.linalg.norm(T_odom_base[:3, 3] - self.poses[-1][:3, 3]))
        travelled = step + (self.travelled[-1] if self.next_id else 0.0)
        cloud = voxel_downsample(points, self.config.voxel_size) if voxelise and points is not None else points
        keyframe = Keyframe(self.next_id, float(stamp), T_odom_base, travelled, cloud, metadata=metadata or {})
        if self._count == len(self._stamps):
            self._stamps, self._poses, self._travelled = (
                np.concatenate([a, np.zeros_like(a)]) for a in (self._stamps, self._poses, self._travelled)
            )
        self._stamps[self._count], self._poses[self._count], self._travelled[self._count] = (
            keyframe.stamp,
            T_odom_base,
            travelled,
        )
        self._count += 1
        self._keyframes[keyframe.id] = keyframe
        if cloud is not None:
            self._with_cloud.append(keyframe.id)
        return keyframe, self._evict()

    def set_encoding(self, keyframe_id: int, encoding: Any) -> list[Eviction]:
        """Cache an encoding on a stored keyframe that still has its cloud; return what was evicted."""
        keyframe = self._keyframes[keyframe_id]
        if keyframe.encoding is None:
            self._with_encoding.append(keyframe_id)
        keyframe.encoding = encoding
        return self._evict()

    def lookup(self, keyframe_id: int, *, need_cloud: bool = True) -> Lookup:
        if not 0 <= keyframe_id < self.next_id:
            return Lookup(None, f"unknown keyframe id {keyframe_id} (known: 0..{self.next_id - 1})")
        keyframe = self._keyframes.get(keyframe_id)
        if keyframe is None:
            return Lookup(None, f"keyframe {keyframe_id} was evicted (keyframe.max_count={self.config.max_count})")
        if need_cloud and keyframe.points is None:
            return Lookup(
                None, f"the cloud of keyframe {keyframe_id} was evicted (keyframe.max_clouds={self.config.max_clouds})"
            )
        return Lookup(keyframe, "")

    def has_cloud(self) -> np.ndarray:
        """Boolean mask over all ids: which keyframes can still be verified."""
        mask = np.zeros(self.next_id, dtype=bool)
        mask[self._with_cloud] = True
        return mask

    def stored(self) -> list[Keyframe]:
        return list(self._keyframes.values())

    def _evict(self) -> list[Eviction]:
        evicted = []
        while len(self._with_encoding) > self.config.max_encodings:
            evicted.append(self._drop_encoding(self._with_encoding[0]))
        while len(self._with_cloud) > self.config.max_clouds:
            keyframe_id = self._with_cloud.pop(0)
            if self._keyframes[keyframe_id].encoding is not None:
                evicted.append(self._drop_encoding(keyframe_id))
            self._keyframes[keyframe_id].points = None
            evicted.append(Eviction(keyframe_id, "cloud"))
        while len(self._keyframes) > self.config.max_count:
            oldest = next(iter(self._keyframes))
            if oldest in self._with_cloud:  # only when max_clouds == max_count
                self._with_cloud.remove(oldest)
                evicted.append(Eviction(oldest, "cloud"))
            if self._keyframes[oldest].encoding is not None:
                evicted.append(self._drop_encoding(oldest))
            del self._keyframes[oldest]
            evicted.append(Eviction(oldest, "keyframe"))
        self.evictions.update(e.what for e in evicted)
        return evicted

    def _drop_encoding(self, keyframe_id: int) -> Eviction:
        self._with_encoding.remove(keyframe_id)
        self._keyframes[keyframe_id].encoding = None
        return Eviction(keyframe_id, "encoding")
