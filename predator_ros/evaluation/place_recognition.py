"""Recall of place-recognition candidates on held-out drives (what `predator-ros benchmark place-recognition`,
benchmarks/place_recognition.py, reports): the keyframes and true revisits of a drive, odometry drifted
to a chosen pair drift, the ranked candidates of each source and recall@k.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pairs import default_tolerance
from predator_ros.geometry.metrics import overlap_fraction
from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg, yaw_of
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.config import LoopConfig
from predator_ros.mapping.place_recognition import LocalMap, MapClosuresIndex, ScanContextIndex

KS = (1, 5, 10)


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

    def revisits(self, min_travel: float, min_overlap: float, max_distance: float) -> dict[int, tuple[set[int], bool]]:
        """{query keyframe: (its true revisits, opposite-direction?, the one overlapping most)}."""
        positions = self.poses[:, :3, 3]
        tree, trees = cKDTree(positions), {}
        found = {}
        for j in range(len(positions)):
            near = [
                i
                for i in tree.query_ball_point(positions[j], max_distance)
                if self.travelled[j] - self.travelled[i] >= min_travel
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
                found[j] = (true, bool(turn > np.pi / 2), best)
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
    for j, (_, _, i) in revisits.items():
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
    method: str, drive: Drive, odometry: np.ndarray | None, local_map: int, min_travel: float, timings: list
) -> list[list[int]]:
    """Per keyframe, up to max(KS) earlier keyframes at least min_travel back, best first."""
    k, config = max(KS), LoopConfig()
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
    stack = LocalMap(local_map, pillar_size=1.0 if method == "scan_context" else None)
    poses = odometry if odometry is not None else drifting_odometry(drive.poses, 1e-3)  # only stacking reads it
    for j, cloud in enumerate(drive.clouds):
        start = clocks()
        handle = index.describe(j, stack.add(poses[j], cloud))
        index.add(j, handle)
        described = clocks()
        allowed = drive.travelled[j] - drive.travelled[:j] >= min_travel
        matches = index.query(handle, allowed, k, max_distance=np.inf)
        timings.append((*np.subtract(described, start), *np.subtract(clocks(), described)))
        out.append([m.target_id for m in matches])
    return out


def clocks() -> tuple[float, float]:
    """(CPU time of this process, wall time): on a shared machine the CPU time is the cost, the wall time
    an upper bound."""
    return time.process_time(), time.perf_counter()


def recall(ranked: list[list[int]], revisits: dict, opposite: bool | None) -> tuple[list[float], int]:
    queries = [j for j, (_, is_opposite, _) in revisits.items() if opposite is None or is_opposite == opposite]
    if not queries:
        return [float("nan")] * len(KS), 0
    return [float(np.mean([bool(set(ranked[j][:k]) & revisits[j][0]) for j in queries])) for k in KS], len(queries)


def evaluate(
    drives: list[Drive], revisits: list[dict], methods: list[str], drifts: list[str], local_map: int, min_travel: float
) -> tuple[list[dict], dict]:
    """Recall@KS per method and drift level (percent or "unbounded"; "radius + scan_context" too when both
    run), and the cost per keyframe of each method: median and p95 (ms) of describe CPU and wall time,
    query CPU and wall, total CPU and wall."""
    rows, timings = [], {m: [] for m in methods}
    for drift in drifts:
        odometry = [
            None if drift == "unbounded" else calibrated_odometry(d, v, float(drift) / 100)
            for d, v in zip(drives, revisits)
        ]
        ranked_by = {}
        for method in methods + (["radius + scan_context"] if {"radius", "scan_context"} <= set(methods) else []):
            if method == "map_closures" and drift != "0":
                continue  # ~0.1 s a keyframe: measured once; its retrieval never reads positions either
            if method == "radius + scan_context":  # as the pipeline merges them: radius's first, then new targets
                radius_first = [[r[: LoopConfig().max_candidates] for r in drive] for drive in ranked_by["radius"]]
                ranked = [
                    [first + [t for t in retrieved if t not in first] for first, retrieved in zip(*pair)]
                    for pair in zip(radius_first, ranked_by["scan_context"])
                ]
            else:
                ranked = [
                    ranked_candidates(method, d, o, local_map, min_travel, timings[method])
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
