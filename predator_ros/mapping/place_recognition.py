"""Place recognition: earlier keyframes that look like a new one, wherever odometry puts them.

The radius search (candidates.py) needs the odometry to bring a revisit within `loop.search_radius`;
a long drift, a restart in a saved map or a second session defeat it. Place recognition proposes
candidates from appearance alone, and PREDATOR (a global method) verifies them without a prior.

Each keyframe is described over a local map: its cloud plus those of the few keyframes before it,
brought into its base frame by odometry (which is locally accurate). Sparse 16-beam scans fill a
bird's-eye descriptor only when a few are stacked. Two descriptors:

  scan_context  a polar grid (rings x sectors) of the maximum point height, after Kim & Kim
                (IROS 2018). The ring key (mean height per ring) does not change with yaw, so a
                nearest-neighbour search over ring keys preselects; then the column shift that best
                aligns the sectors gives the distance (1 - mean cosine of the columns), yaw-invariant,
                so an opposite-direction revisit matches. numpy only, a few ms a keyframe.
  map_closures  density-map BEV images with ORB features and 2-D RANSAC (the `map-closures` package,
                Gupta et al., ICRA 2024). Its database cannot drop entries, so it is unbounded.

Descriptors are kept for at most `capacity` keyframes (oldest dropped first, as their clouds are).
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert
from predator_ros.mapping.candidates import Candidate
from predator_ros.mapping.config import LoopConfig
from predator_ros.mapping.keyframes import KeyframeBuffer

METHODS = ("none", "scan_context", "map_closures")


class Match(NamedTuple):
    target_id: int  # an earlier keyframe
    distance: float  # descriptor distance, lower is more alike (scan_context: 0..1; map_closures: 1 / inliers)


class LocalMap:
    """The last `size` keyframes, stacked in the newest keyframe's base frame.

    Each keyframe is kept as pillars: the highest point of each `pillar_size` cell in x/y (float32).
    A max-height descriptor sees the same, and a stack of five 64-beam keyframes shrinks from ~100k
    points to a few thousand, which keeps the descriptor within a few ms on the scan thread.
    """

    def __init__(self, size: int, pillar_size: float | None = 1.0):
        self.pillar_size = pillar_size  # None: keep the clouds whole (map_closures counts point density)
        self._recent: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=size)  # (T_odom_base, points)

    def clear(self) -> None:
        """Forget the recent keyframes (a new session: another odometry frame)."""
        self._recent.clear()

    def add(self, T_odom_base: np.ndarray, cloud: np.ndarray) -> np.ndarray:
        """Add a keyframe; return its local map (M, 3) float32 in its base frame."""
        points = np.asarray(cloud, dtype=np.float32) if self.pillar_size is None else pillars(cloud, self.pillar_size)
        self._recent.append((np.asarray(T_odom_base, dtype=float), points))
        T_base_odom = invert(self._recent[-1][0])
        # float32: a float64 (N, 3) @ (3, 3) product is an order of magnitude slower here
        return np.concatenate(
            [
                points @ (T_base_odom @ T)[:3, :3].T.astype(np.float32) + (T_base_odom @ T)[:3, 3].astype(np.float32)
                for T, points in self._recent
            ]
        )


def pillars(points: np.ndarray, size: float) -> np.ndarray:
    """The highest point of each size x size cell in x/y, as (cell centre x, y, max z) float32."""
    points = np.asarray(points, dtype=np.float32)
    cells = np.floor(points[:, :2] / size).astype(np.int64)
    unique, inverse = np.unique(cells[:, 0] << 32 | (cells[:, 1] & 0xFFFFFFFF), return_inverse=True)
    top = np.full(len(unique), -np.inf, dtype=np.float32)
    np.maximum.at(top, inverse, points[:, 2])
    x, y = unique >> 32, (unique & 0xFFFFFFFF).astype(np.uint32).view(np.int32)
    return np.column_stack([(x + 0.5) * size, (y + 0.5) * size, top]).astype(np.float32)


class ScanContext:
    """Polar max-height grid of a cloud in its base frame (z up, x forward): (rings, sectors) float32."""

    def __init__(self, rings: int = 20, sectors: int = 60, max_range: float = 80.0, height_offset: float = 2.0):
        self.rings, self.sectors, self.max_range = rings, sectors, max_range
        self.height_offset = height_offset  # added to z so the ground under a car-mounted sensor is > 0

    def describe(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=float)
        radius = np.hypot(points[:, 0], points[:, 1])
        keep = (radius < self.max_range) & (radius > 0.5)
        ring = (radius[keep] * (self.rings / self.max_range)).astype(np.int64)
        sector = ((np.arctan2(points[keep, 1], points[keep, 0]) + np.pi) * (self.sectors / (2 * np.pi))).astype(
            np.int64
        ) % self.sectors
        grid = np.zeros(self.rings * self.sectors, dtype=np.float32)
        np.maximum.at(grid, ring * self.sectors + sector, np.maximum(points[keep, 2] + self.height_offset, 0.0))
        return grid.reshape(self.rings, self.sectors)

    @staticmethod
    def ring_key(descriptor: np.ndarray) -> np.ndarray:
        return descriptor.mean(axis=-1)

    def distances(self, query: np.ndarray, others: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance (M,), best shift in sectors (M,)) of `query` (R, S) to each of `others` (M, R, S).

        distance = 1 - mean cosine similarity of the columns (sectors) both grids fill, minimised over
        the cyclic column shift of `others`: a yaw of the sensor is a shift of the columns.
        """
        q = _unit_columns(query)  # (R, S)
        o = _unit_columns(others)  # (M, R, S)
        filled = (np.linalg.norm(query, axis=0) > 0)[None, :, None] & (np.linalg.norm(others, axis=1) > 0)[:, None]
        similarity = np.einsum("ri,mrj->mij", q, o)  # cosine of query column i with other column j
        shifts = (np.arange(self.sectors)[:, None] + np.arange(self.sectors)[None, :]) % self.sectors  # [s, i]
        rows = np.arange(self.sectors)[None, :]
        per_shift = similarity[:, rows, shifts].sum(axis=2)  # (M, shift): columns i and i + shift
        counts = filled[:, rows, shifts].sum(axis=2)
        score = per_shift / np.maximum(counts, 1)
        best = score.argmax(axis=1)
        return 1.0 - score[np.arange(len(others)), best], best


def _unit_columns(grid: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(grid, axis=-2, keepdims=True)
    return grid / np.where(norm > 0, norm, 1.0)


class ScanContextIndex:
    """Scan Context descriptors of up to `capacity` keyframes (a ring buffer grown by doubling);
    top-k retrieval among allowed ids: ring keys preselect, column-shift distances rank.

    A query is also described as if taken `lateral` metres to each side: a revisit in the other lane
    or the other direction is 3-7 m aside, which moves every point by a ring or more near the sensor.
    (Measured on the held-out drives: recall@5 0.85 -> 0.92, docs/BENCHMARKS.md#place-recognition.)
    """

    def __init__(
        self,
        capacity: int,
        preselect: int = 50,
        descriptor: ScanContext | None = None,
        lateral: tuple[float, ...] = (-4.0, 4.0),
    ):
        self.descriptor = descriptor or ScanContext()
        self.capacity, self.preselect, self.lateral = capacity, preselect, lateral
        self._count = 0  # descriptors ever added; slot of the next one: _count % capacity
        self._ids = np.full(0, -1, dtype=np.int64)
        self._grids = np.zeros((0, self.descriptor.rings, self.descriptor.sectors), dtype=np.float32)
        self._keys = np.zeros((0, self.descriptor.rings), dtype=np.float32)

    def __len__(self) -> int:
        return min(self._count, self.capacity)

    @property
    def ids(self) -> np.ndarray:
        """The keyframe ids stored (at most capacity of them, the newest)."""
        return self._ids[self._ids >= 0].copy()

    def describe(self, keyframe_id: int, local_map: np.ndarray) -> np.ndarray:
        """The query handle of a local map: its grid, then those shifted sideways (V, R, S); pure (any thread)."""
        shifts = [np.zeros(3, dtype=np.float32)] + [np.array([0, y, 0], dtype=np.float32) for y in self.lateral]
        return np.stack([self.descriptor.describe(local_map + shift) for shift in shifts])

    def add(self, keyframe_id: int, handle: np.ndarray) -> None:
        """Store a keyframe's grid (ids increase), replacing the oldest beyond capacity."""
        grid = handle[0]
        slot = self._count % self.capacity
        if slot == len(self._ids):
            size = min(max(64, 2 * len(self._ids)), self.capacity) - len(self._ids)
            self._ids = np.r_[self._ids, np.full(size, -1, dtype=np.int64)]
            self._grids = np.concatenate([self._grids, np.zeros((size, *grid.shape), dtype=np.float32)])
            self._keys = np.concatenate([self._keys, np.zeros((size, len(grid)), dtype=np.float32)])
        self._ids[slot], self._grids[slot], self._keys[slot] = keyframe_id, grid, self.descriptor.ring_key(grid)
        self._count += 1

    def query(self, handle: np.ndarray, allowed: np.ndarray, k: int, max_distance: float) -> list[Match]:
        """The `k` stored keyframes closest to any grid of `handle` among ids where `allowed` (bool, by id)
        is true, at most `max_distance` away, closest first."""
        ids = self._ids
        rows = np.flatnonzero((ids >= 0) & (ids < len(allowed)))
        rows = rows[allowed[ids[rows]]]
        if len(rows) == 0:
            return []
        best = {}
        for grid in handle:
            key_distance = np.linalg.norm(self._keys[rows] - self.descriptor.ring_key(grid), axis=1)
            near = rows[np.argsort(key_distance, kind="stable")[: self.preselect]]
            for row, value in zip(near, self.descriptor.distances(grid, self._grids[near])[0]):
                best[row] = min(best.get(row, np.inf), value)
        rows, distance = np.array(list(best)), np.array(list(best.values()))
        order = np.argsort(distance, kind="stable")[:k]
        return [Match(int(ids[rows[i]]), float(distance[i])) for i in order if distance[i] <= max_distance]


class MapClosuresIndex:
    """The `map-closures` database: each add also queries the keyframes added before it.

    Its top-k comes from one call that inserts the query, so `describe` keeps the answer for `query`.
    It cannot describe a cloud without inserting it, so it cannot relocalize.
    """

    def __init__(self, capacity: int, fetch: int = 100):
        try:
            from map_closures.map_closures import MapClosures
        except ImportError as error:
            raise ImportError(
                "loop.place_recognition 'map_closures' needs the map-closures package: "
                "pip install --no-deps map-closures==2.2.0"
            ) from error
        self._closures = MapClosures()
        self.capacity, self.fetch = capacity, fetch  # capacity is not enforced: the database cannot drop entries
        self._count = 0
        self._last: tuple[int, list[Match]] | None = None

    def __len__(self) -> int:
        return self._count

    def describe(self, keyframe_id: int, local_map: np.ndarray) -> int:
        """Insert the local map and keep its top matches among the earlier ones; the handle is the id."""
        found = self._closures.get_top_k_closures(keyframe_id, np.asarray(local_map, dtype=float), self.fetch)
        self._last = (keyframe_id, [Match(int(c.source_id), 1.0 / max(int(c.number_of_inliers), 1)) for c in found])
        self._count += 1
        return keyframe_id

    def add(self, keyframe_id: int, handle: int) -> None:
        """Nothing left to store: `describe` inserted it."""

    def query(self, keyframe_id: int, allowed: np.ndarray, k: int, max_distance: float) -> list[Match]:
        if self._last is None or self._last[0] != keyframe_id:
            return []
        matches = [
            m
            for m in self._last[1]
            if m.target_id < len(allowed) and allowed[m.target_id] and m.distance <= max_distance
        ]
        return sorted(matches, key=lambda m: m.distance)[:k]


class PlaceRecognition:
    """The pipeline's second candidate source: describe each keyframe's local map, retrieve the top-k.

    `describe` runs on the scan thread outside the pipeline lock; `add`, `find` and `catch_up` under it.
    """

    def __init__(self, method: str, local_map: int, capacity: int):
        if method == "scan_context":
            self.index = ScanContextIndex(capacity)
        elif method == "map_closures":
            self.index = MapClosuresIndex(capacity)
        else:
            raise ValueError(f"unknown place recognition {method!r}; choose one of {', '.join(METHODS[1:])}")
        self.local_map = LocalMap(local_map, pillar_size=1.0 if method == "scan_context" else None)
        self.next_id = 0  # keyframes before it are described (or were skipped: no cloud)

    def describe(self, keyframe_id: int, T_odom_base: np.ndarray, cloud: np.ndarray):
        return self.index.describe(keyframe_id, self.local_map.add(T_odom_base, cloud))

    def add(self, keyframe_id: int, handle) -> None:
        self.index.add(keyframe_id, handle)
        self.next_id = keyframe_id + 1

    def catch_up(self, keyframes: KeyframeBuffer, until: int) -> None:
        """Describe the stored keyframes from `next_id` to `until` - 1 (e.g. loaded from a saved map)."""
        if self.next_id >= until:
            return
        for keyframe in keyframes.stored():
            if self.next_id <= keyframe.id < until and keyframe.points is not None:
                self.add(keyframe.id, self.describe(keyframe.id, keyframe.T_odom_base, keyframe.points))
        self.next_id = max(self.next_id, until)

    def start_session(self, keyframes: KeyframeBuffer, first_id: int) -> None:
        """Describe the stored keyframes before `first_id`; later local maps stack none of them."""
        self.catch_up(keyframes, first_id)
        self.local_map.clear()

    def find(
        self, query_id: int, handle, allowed: np.ndarray, positions: np.ndarray, config: LoopConfig
    ) -> list[Candidate]:
        """Up to `place_recognition_top_k` candidates among `allowed` ids (bool mask), most alike first.
        `distance` is between the estimated positions, for logs only: retrieval never reads them."""
        matches = self.index.query(
            handle, allowed, config.place_recognition_top_k, config.place_recognition_max_distance
        )
        return [
            Candidate(
                query_id,
                m.target_id,
                float(np.linalg.norm(positions[m.target_id] - positions[query_id])),
                origin="place_recognition",
            )
            for m in matches
        ]


def place_recognition(config: LoopConfig, capacity: int) -> PlaceRecognition | None:
    """The configured source (None for 'none'); descriptors kept for `capacity` keyframes (keyframe.max_clouds)."""
    if config.place_recognition == "none":
        return None
    return PlaceRecognition(config.place_recognition, config.place_recognition_local_map, capacity)
