"""Recall of place-recognition candidates on held-out drives (what `predator-ros benchmark place-recognition`,
benchmarks/place_recognition.py, reports): the keyframes and true revisits of a drive, odometry drifted
to a chosen pair drift, the ranked candidates of each source and recall@k, overall, by the distance to the
nearest true revisit and by the best overlap, and per revisit event (the pairs of one pass, grouped as
evaluation/loops.py groups them): an event is proposed when one of its keyframes has a true revisit among
its first candidates.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pairs import default_tolerance
from predator_ros.evaluation.loops import REVISIT_MIN_PATH_RATIO, group_events
from predator_ros.geometry.metrics import overlap_fraction
from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg, yaw_of
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.config import LoopConfig
from predator_ros.mapping.place_recognition import LocalMap, MapClosuresIndex, ScanContextIndex

KS = (1, 5, 10)
DISTANCE_BINS = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)  # m to the nearest true revisit
OVERLAP_BINS = (0.1, 0.2, 0.3, 0.5, 1.01)  # best ground-truth overlap with a true revisit
EVENT_K = 3  # candidates per keyframe and source that count for an event (loop.max_candidates, place_recognition_top_k)


class Revisit(NamedTuple):
    """The true revisits of one query keyframe."""

    true: set[int]
    opposite: bool  # the best-overlapping one was driven more than 90 deg the other way
    best: int  # the one overlapping most
    pairs: dict[int, tuple[float, float]]  # {true revisit: (true distance m, ground-truth overlap)}

    @property
    def nearest_m(self) -> float:
        return min(distance for distance, _ in self.pairs.values())

    @property
    def overlap(self) -> float:
        return self.pairs[self.best][1]


class Drive:
    """Keyframes of one sequence: ids of the scans, true poses, path length, clouds, true revisits."""

    def __init__(self, root: Path, sequence: str, voxel_size: float, max_scans: int | None):
        kitti = KittiSequence(root, sequence)
        poses = kitti.poses[:max_scans]
        chosen = [0]
        for i in range(1, len(poses)):  # the pipeline's keyframe rule, on the true motion
            motion = invert(poses[chosen[-1]]) @ poses[i]
            if np.linalg.norm(motion[:3, 3]) >= 1.5 or rotation_angle_deg(motion[:3, :3]) >= 15.0:
                chosen.append(i)
        self.name, self.scans, self.poses = sequence, np.array(chosen), poses[chosen]
        self.travelled = np.r_[0, np.cumsum(np.linalg.norm(np.diff(self.poses[:, :3, 3], axis=0), axis=1))]
        self.clouds = [voxel_downsample(kitti.scan(i)[:, :3].astype(float), voxel_size) for i in chosen]
        self.tolerance = default_tolerance(voxel_size)

    def revisits(self, min_travel: float, min_overlap: float, max_distance: float) -> dict[int, Revisit]:
        """{query keyframe: its true revisits}: at least `min_travel` back along the path and at least
        REVISIT_MIN_PATH_RATIO times their distance (as the replay's evaluation: the drive went away and came back)."""
        positions = self.poses[:, :3, 3]
        tree, trees = cKDTree(positions), {}
        found = {}
        for j in range(len(positions)):
            near = [
                i
                for i in tree.query_ball_point(positions[j], max_distance)
                if self.travelled[j] - self.travelled[i]
                >= max(min_travel, REVISIT_MIN_PATH_RATIO * np.linalg.norm(positions[j] - positions[i]))
            ]
            overlaps = {}
            for i in near:
                trees.setdefault(i, cKDTree(self.clouds[i]))
                overlaps[i] = overlap_fraction(
                    self.clouds[j], self.clouds[i], invert(self.poses[i]) @ self.poses[j], self.tolerance, trees[i]
                )
            true = {i for i, overlap in overlaps.items() if overlap >= min_overlap}
            if true:
                best = max(true, key=overlaps.get)
                turn = abs((yaw_of(self.poses[j]) - yaw_of(self.poses[best]) + np.pi) % (2 * np.pi) - np.pi)
                pairs = {i: (float(np.linalg.norm(positions[j] - positions[i])), float(overlaps[i])) for i in true}
                found[j] = Revisit(true, bool(turn > np.pi / 2), best, pairs)
        return found


def drifting_odometry(poses: np.ndarray, yaw_rate: float, scale_error: float = 0.01) -> np.ndarray:
    """The truth with each step `scale_error` too long and turned by `yaw_rate` (rad/m) too much."""
    odometry = [poses[0]]
    for a, b in zip(poses[:-1], poses[1:]):
        step = invert(a) @ b
        length = np.linalg.norm(step[:3, 3])
        step[:3, 3] *= 1 + scale_error
        odometry.append(odometry[-1] @ step @ from_xyz_rpy(0, 0, 0, 0, 0, yaw_rate * length))
    return np.array(odometry)


def pair_drift(drive: Drive, odometry: np.ndarray, revisits: dict) -> float:
    """Mean over revisit keyframes of the error of their relative position to the best true revisit,
    per metre driven between them."""
    errors = []
    for j, revisit in revisits.items():
        i = revisit.best
        estimated, true = odometry[j, :3, 3] - odometry[i, :3, 3], drive.poses[j, :3, 3] - drive.poses[i, :3, 3]
        errors.append(np.linalg.norm(estimated - true) / (drive.travelled[j] - drive.travelled[i]))
    return float(np.mean(errors)) if errors else 0.0


def calibrated_odometry(drive: Drive, revisits: dict, drift: float) -> np.ndarray:
    """Drifting odometry whose pair drift is `drift` (within 5 %), by bisection on the heading rate."""
    low, high = 0.0, 0.01
    for _ in range(30):
        odometry = drifting_odometry(drive.poses, (low + high) / 2, scale_error=0.01 if drift else 0.0)
        measured = pair_drift(drive, odometry, revisits)
        if abs(measured - drift) <= 0.05 * drift or drift == 0:
            break
        low, high = ((low + high) / 2, high) if measured < drift else (low, (low + high) / 2)
    return odometry if drift else drive.poses.copy()


def ranked_candidates(
    method: str, drive: Drive, odometry: np.ndarray | None, config: LoopConfig, min_travel: float, timings: list
) -> list[list[int]]:
    """Per keyframe, up to max(KS) earlier keyframes at least min_travel back, best first (the radius search
    within `config.search_radius`, Scan Context as `config` sets it)."""
    k = max(KS)
    # the pipeline's threshold on Scan Context (map_closures' is on 1 / inliers, not comparable here)
    max_distance = config.place_recognition_max_distance if method == "scan_context" else np.inf
    out = []
    if method == "radius":
        if odometry is None:
            return [[] for _ in drive.clouds]
        positions = odometry[:, :3, 3]
        for j in range(len(positions)):
            start = clocks()
            eligible = np.flatnonzero(drive.travelled[j] - drive.travelled[:j] >= min_travel)
            distance = np.linalg.norm(positions[eligible] - positions[j], axis=1)
            inside = distance <= config.search_radius
            out.append(eligible[inside][np.argsort(distance[inside], kind="stable")][:k].tolist())
            timings.append((0.0, 0.0, *np.subtract(clocks(), start)))
        return out
    index = (
        ScanContextIndex(capacity=len(drive.clouds))
        if method == "scan_context"
        else MapClosuresIndex(capacity=len(drive.clouds), fetch=k + 200)
    )
    stack = LocalMap(config.place_recognition_local_map, pillar_size=1.0 if method == "scan_context" else None)
    poses = odometry if odometry is not None else drifting_odometry(drive.poses, 1e-3)  # only stacking reads it
    for j, cloud in enumerate(drive.clouds):
        start = clocks()
        handle = index.describe(j, stack.add(poses[j], cloud))
        index.add(j, handle)
        described = clocks()
        allowed = drive.travelled[j] - drive.travelled[:j] >= min_travel
        matches = index.query(handle, allowed, k, max_distance=max_distance)
        timings.append((*np.subtract(described, start), *np.subtract(clocks(), described)))
        out.append([m.target_id for m in matches])
    return out


def clocks() -> tuple[float, float]:
    """(CPU time of this process, wall time): on a shared machine the CPU time is the cost, the wall time
    an upper bound."""
    return time.process_time(), time.perf_counter()


def recall(ranked: list[list[int]], revisits: dict, opposite: bool | None) -> tuple[list[float], int]:
    queries = [j for j, revisit in revisits.items() if opposite is None or revisit.opposite == opposite]
    if not queries:
        return [float("nan")] * len(KS), 0
    return [float(np.mean([bool(set(ranked[j][:k]) & revisits[j].true) for j in queries])) for k in KS], len(queries)


def binned_recall(ranked: list[list[int]], revisits: dict, k: int, value, bins) -> list[tuple[int, int]]:
    """(hits, queries) per bin of `value(revisit)` (bins: edges), a hit = a true revisit among the first k."""
    counts = [[0, 0] for _ in bins[:-1]]
    for j, revisit in revisits.items():
        b = int(np.searchsorted(bins, value(revisit), side="right")) - 1
        if 0 <= b < len(counts):
            counts[b][0] += bool(set(ranked[j][:k]) & revisit.true)
            counts[b][1] += 1
    return [tuple(c) for c in counts]


def revisit_events(revisits: dict) -> list[list[tuple[int, int]]]:
    """The true (query, revisit) pairs grouped into passes, as the replay's evaluation groups them."""
    return group_events(sorted((j, i) for j, revisit in revisits.items() for i in revisit.true))


def events_proposed(ranked: list[list[int]], revisits: dict, k: int) -> list[dict]:
    """Per revisit event: its keyframe pairs, nearest distance, best overlap, and whether one of its query
    keyframes has one of the event's revisits among its first k candidates."""
    out = []
    for event in revisit_events(revisits):
        detail = [revisits[j].pairs[i] for j, i in event]
        out.append(
            {
                "queries": [int(min(j for j, _ in event)), int(max(j for j, _ in event))],  # first, last
                "pairs": len(event),
                "nearest_m": min(d for d, _ in detail),
                "best_overlap": max(o for _, o in detail),
                "proposed": any(i in ranked[j][:k] for j, i in event),
            }
        )
    return out


def evaluate(
    drives: list[Drive],
    revisits: list[dict],
    methods: list[str],
    drifts: list[str],
    config: LoopConfig,
    min_travel: float,
    other_radii: tuple[float, ...] = (),
) -> tuple[list[dict], dict]:
    """Recall@KS per method and drift level (percent or "unbounded"; "radius + scan_context" too when both
    run; with "radius", also "radius R m" of each of `other_radii`), recall@5 by distance and by overlap bin, the revisit events proposed at EVENT_K candidates a source,
    and the cost per keyframe of each method: median and p95 (ms) of describe CPU and wall time,
    query CPU and wall, total CPU and wall."""
    rows, timings = [], {m: [] for m in methods}
    radii = [f"radius {r:g} m" for r in other_radii] if "radius" in methods else []
    # Scan Context also without the pipeline's distance threshold: how much of its recall the threshold costs
    unthresholded = ["scan_context, no threshold"] if "scan_context" in methods else []
    for drift in drifts:
        odometry = [
            None if drift == "unbounded" else calibrated_odometry(d, v, float(drift) / 100)
            for d, v in zip(drives, revisits)
        ]
        ranked_by = {}
        combined = ["radius + scan_context"] if {"radius", "scan_context"} <= set(methods) else []
        for method in methods + radii + unthresholded + combined:
            if method == "map_closures" and drift != "0":
                continue  # ~0.1 s a keyframe: measured once; its retrieval never reads positions either
            if method == "radius + scan_context":  # as the pipeline merges them: radius's first, then new targets
                radius_first = [[r[: config.max_candidates] for r in drive] for drive in ranked_by["radius"]]
                ranked = [
                    [first + [t for t in retrieved if t not in first] for first, retrieved in zip(*pair)]
                    for pair in zip(radius_first, ranked_by["scan_context"])
                ]
            elif method in radii:
                radius = other_radii[radii.index(method)]
                other = config.model_copy(update={"search_radius": radius})
                ranked = [ranked_candidates("radius", d, o, other, min_travel, []) for d, o in zip(drives, odometry)]
            elif method in unthresholded:
                other = config.model_copy(update={"place_recognition_max_distance": 1.0})
                ranked = [
                    ranked_candidates("scan_context", d, o, other, min_travel, []) for d, o in zip(drives, odometry)
                ]
            else:
                ranked = [
                    ranked_candidates(method, d, o, config, min_travel, timings[method])
                    for d, o in zip(drives, odometry)
                ]
            ranked_by[method] = ranked
            result = {"method": method, "drift": drift}
            for name, opposite in (("all", None), ("same", False), ("opposite", True)):
                per_drive = [recall(r, v, opposite) for r, v in zip(ranked, revisits)]
                count = sum(n for _, n in per_drive)
                result[name] = [
                    float(np.nansum([v[i] * n for v, n in per_drive]) / max(count, 1)) for i in range(len(KS))
                ]
                result[f"{name}_count"] = count
            for name, value, bins in (
                ("by_distance", lambda r: r.nearest_m, DISTANCE_BINS),
                ("by_overlap", lambda r: r.overlap, OVERLAP_BINS),
            ):
                per_drive = [binned_recall(r, v, 5, value, bins) for r, v in zip(ranked, revisits)]
                result[name] = [[sum(d[b][i] for d in per_drive) for i in (0, 1)] for b in range(len(bins) - 1)]
            k_event = EVENT_K * (2 if method == "radius + scan_context" else 1)
            result["events"] = {d.name: events_proposed(r, v, k_event) for d, r, v in zip(drives, ranked, revisits)}
            if drift != "unbounded":
                result["measured_drift"] = float(
                    np.mean([pair_drift(d, o, v) for d, o, v in zip(drives, odometry, revisits)])
                )
            rows.append(result)
            print(json.dumps(result), flush=True)  # progress: one line per method and drift
    costs = {}
    for method, samples in timings.items():  # columns: describe cpu, wall, query cpu, wall -> + total cpu, wall
        if samples:
            ms = np.array(samples) * 1000
            ms = np.column_stack([ms, ms[:, 0] + ms[:, 2], ms[:, 1] + ms[:, 3]])
            costs[method] = [[float(np.percentile(ms[:, c], p)) for p in (50, 95)] for c in range(6)]
    return rows, costs
