"""Place-recognition benchmark: is a true revisit among the top-k loop candidates, against odometry drift?

    nice -n 10 predator-ros benchmark place-recognition \
        --out runs/benchmark_place_recognition.json --write-markdown docs/BENCHMARKS.md

Keyframes are taken along each held-out drive as the pipeline takes them (every 1.5 m or 15 deg), with
voxelised clouds (0.3 m). A revisit keyframe has at least one true revisit: an earlier keyframe at
least `--min-travel` back along the path whose cloud overlaps it by >= `--min-overlap` under the true
pose (Eq. 1 of PREDATOR, tolerance 1.5 voxels), within `--max-distance` (as the data generator's
revisit pairs: 30 m). It is opposite-direction when the best-overlapping
true revisit was driven more than 90 deg the other way. Recall@k: the share of revisit keyframes
with a true revisit among the first k candidates, each source gated like the pipeline (min travel).

Odometry is the truth with a 1 % scale error and a heading drift per metre, the heading rate chosen
(by bisection) so that the relative position of each revisit pair is off by `drift` times the path
driven between them, on average; "unbounded" means no prior at all (the radius search then has
nothing; place recognition never reads positions). Local maps for the descriptors are stacked with
the drifting odometry (for "unbounded", with 1e-3 rad/m heading drift). Timings: per keyframe,
descriptor (local map + describe) and query, CPU time and wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.benchmarks.results import store, write_section
from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pairs import default_tolerance
from predator_ros.geometry.metrics import overlap_fraction
from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg, yaw_of
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.config import LoopConfig
from predator_ros.mapping.place_recognition import LocalMap, MapClosuresIndex, ScanContextIndex

KS = (1, 5, 10)
DRIFTS = ("0", "3", "10", "unbounded")


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data-root", type=Path, default=Path("runs/data/synthetic_kitti"))
    parser.add_argument("--sequences", nargs="+", default=["07", "08", "09"])
    parser.add_argument(
        "--methods",
        nargs="+",
        default=["radius", "scan_context", "map_closures"],
        choices=["radius", "scan_context", "map_closures"],
    )
    parser.add_argument("--drifts", nargs="+", default=list(DRIFTS), choices=DRIFTS, help="percent, or unbounded")
    parser.add_argument(
        "--local-map",
        type=int,
        default=LoopConfig().place_recognition_local_map,
        help="keyframes stacked per descriptor",
    )
    parser.add_argument("--min-overlap", type=float, default=0.1)
    parser.add_argument("--min-travel", type=float, default=50.0)
    parser.add_argument(
        "--max-distance",
        type=float,
        default=30.0,
        help="true revisits lie within this distance (m): farther back on a straight road is no loop",
    )
    parser.add_argument("--voxel-size", type=float, default=0.3)
    parser.add_argument("--max-scans", type=int, default=None, help="only the first N scans of each sequence")
    parser.add_argument("--out", type=Path, default=None, help="JSON with every number")
    parser.add_argument("--write-markdown", type=Path, default=None, help="replace '## Place recognition' here")
    return parser.parse_args(argv)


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


def machine() -> str:
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if line.startswith("model name")
        ),
        platform.processor(),
    )
    return f"shared {os.cpu_count()}-core machine ({cpu}), load average {os.getloadavg()[0]:.1f} at start"


def markdown(rows: list[dict], costs: dict, summary: dict, argv: list[str], host: str) -> str:
    command = "nice -n 10 predator-ros benchmark place-recognition " + " ".join(shlex.quote(a) for a in argv)
    lines = [
        f"Command:\n\n```\n{command}\n```\n",
        f"Machine: {host}; timings are upper bounds (other jobs ran meanwhile).\n",
        f"Drives: {summary['drives']}. Revisit keyframes: {summary['revisits']} "
        f"({summary['opposite']} opposite-direction), a true revisit = ground-truth overlap >= "
        f"{summary['min_overlap']:.0%}, >= {summary['min_travel']:.0f} m travelled and <= "
        f"{summary['max_distance']:.0f} m apart. Recall@k = share of "
        "revisit keyframes with a true revisit among the first k candidates (same / opposite direction).\n",
        "| source | drift | recall@1 | recall@5 | recall@10 | same dir. @5 | opposite @5 |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        drift = "unbounded" if r["drift"] == "unbounded" else f"{r['drift']} % (measured {r['measured_drift']:.1%})"
        lines.append(
            f"| {r['method']} | {drift} | "
            + " | ".join(f"{v:.2f}" for v in r["all"])
            + f" | {r['same'][1]:.2f} | {r['opposite'][1]:.2f} |"
        )
    lines += [
        "",
        "Cost per keyframe, CPU time (wall time, an upper bound on this shared machine), median / p95 (ms):\n",
        "| source | descriptor (local map + describe) | query (top-k) | total |",
        "| --- | --- | --- | --- |",
    ]
    for method, (describe_cpu, describe_wall, query_cpu, query_wall, total_cpu, total_wall) in costs.items():
        lines.append(
            f"| {method} | "
            + " | ".join(
                f"{cpu[0]:.1f} / {cpu[1]:.1f} ({wall[0]:.1f} / {wall[1]:.1f})"
                for cpu, wall in ((describe_cpu, describe_wall), (query_cpu, query_wall), (total_cpu, total_wall))
            )
            + " |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    host = machine()
    drives = [Drive(args.data_root, s, args.voxel_size, args.max_scans) for s in args.sequences]
    revisits = [d.revisits(args.min_travel, args.min_overlap, args.max_distance) for d in drives]
    rows, timings = [], {m: [] for m in args.methods}
    for drift in args.drifts:
        odometry = [
            None if drift == "unbounded" else calibrated_odometry(d, v, float(drift) / 100)
            for d, v in zip(drives, revisits)
        ]
        ranked_by = {}
        for method in args.methods + (
            ["radius + scan_context"] if {"radius", "scan_context"} <= set(args.methods) else []
        ):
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
                    ranked_candidates(method, d, o, args.local_map, args.min_travel, timings[method])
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
            print(json.dumps(result), flush=True)
    costs = {}
    for method, samples in timings.items():  # columns: describe cpu, wall, query cpu, wall -> + total cpu, wall
        if samples:
            ms = np.array(samples) * 1000
            ms = np.column_stack([ms, ms[:, 0] + ms[:, 2], ms[:, 1] + ms[:, 3]])
            costs[method] = [[float(np.percentile(ms[:, c], p)) for p in (50, 95)] for c in range(6)]
    summary = {
        "drives": ", ".join(f"{d.name} ({len(d.clouds)} keyframes, {d.travelled[-1]:.0f} m)" for d in drives),
        "revisits": sum(len(v) for v in revisits),
        "opposite": sum(o for v in revisits for _, o, _ in v.values()),
        "min_overlap": args.min_overlap,
        "min_travel": args.min_travel,
        "max_distance": args.max_distance,
    }
    print(json.dumps({"summary": summary, "costs": costs}))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"summary": summary, "rows": rows, "costs": costs, "machine": host}, indent=1))
    if args.write_markdown:
        write_section(args.write_markdown, "## Place recognition", markdown(rows, costs, summary, argv, host))
        store(
            "place_recognition",
            {"summary": summary, "rows": rows, "costs": costs, "machine": host},
            args.write_markdown,
        )
    return 0
