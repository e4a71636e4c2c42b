"""Relocalization benchmark: find held-out scans in a map of about 1000 keyframes, with no prior.

    nice -n 10 predator-ros benchmark relocalization \
        --out runs/benchmark_relocalization.json --write-markdown docs/BENCHMARKS.md

The map holds the keyframes of the held-out drives (every scan but every `--query-every`-th one, true
poses; each drive in a region of its own of one map frame), voxelised as the pipeline does, and is
searched by the node's Relocalizer (Scan Context top-k, PREDATOR with the shipped weights, prior-free
acceptance). In-map queries are the scans left out; a query succeeds when it is found within
`--max-error-m` / `--max-error-deg` of its true pose (found elsewhere counts as wrong). Outside queries are
scans of another drive, in a world the map does not hold: "not found" is right, anything found is wrong.
Time per query is wall and CPU time of the whole call (descriptor, retrieval, PREDATOR on the query and on
up to top-k keyframes, whose encodings are then cached); indexing the map happens once, before, and is
reported on its own.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report, link, write_json
from predator_ros.data.kitti import KittiSequence
from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.mapping.relocalization import Relocalizer
from predator_ros.mapping.verifiers import build_verification
from predator_ros.tool import given_argv, tool

REGION_M = 10_000.0  # drives are placed this far apart in the map frame


def build_map(root: Path, sequences: list[str], query_every: int, verification) -> tuple:
    """(pipeline holding the map, in-map queries [(sequence, scan index, T_map_base)])."""
    config = with_updates(
        MappingConfig(),
        {
            "keyframe.distance": 0.05,
            "pose_graph.enabled": False,
            "loop.place_recognition": "none",
            "loop.min_travel": 1e6,
        },
    )
    pipeline = LoopClosurePipeline(config, **verification.pipeline_arguments())
    queries, stamp = [], 0.0
    for region, name in enumerate(sequences):
        drive = KittiSequence(root, name)
        offset = from_xyz_rpy(REGION_M * region, 0.0, 0.0, 0.0, 0.0, 0.0)
        for i in range(len(drive)):
            T_map_base = offset @ drive.poses[i]
            if i % query_every == query_every // 2:
                queries.append((name, i, T_map_base))
                continue
            stamp += 1.0
            pipeline.process_scan(stamp, drive.scan(i)[:, :3].astype(float), T_map_base)
    return pipeline, queries


def evenly(items: list, count: int) -> list:
    return [items[int(i)] for i in np.linspace(0, len(items) - 1, min(count, len(items)))]


def query(relocalizer: Relocalizer, points: np.ndarray, truth: np.ndarray | None, args) -> dict:
    wall, cpu = time.perf_counter(), time.process_time()
    found = relocalizer(points)
    record = {
        "wall_s": time.perf_counter() - wall,
        "cpu_s": time.process_time() - cpu,
        "found": found.found,
        "reason": found.reason,
        "tried": len(found.tried),
        "keyframe_id": found.keyframe_id,
    }
    if found.found and truth is not None:
        error = invert(truth) @ found.T_map_base
        record["error_m"], record["error_deg"] = float(np.linalg.norm(error[:3, 3])), rotation_angle_deg(error[:3, :3])
        record["correct"] = record["error_m"] <= args.max_error_m and record["error_deg"] <= args.max_error_deg
    return record


def run(args: SimpleNamespace) -> dict:
    """Build the map, index it, run every query; return the summary and the records."""
    load = os.getloadavg()
    verification = build_verification("predator")
    started = time.perf_counter()
    pipeline, left_out = build_map(args.data_root, args.map_sequences, args.query_every, verification)
    built_s = time.perf_counter() - started
    relocalizer = Relocalizer(pipeline)
    started = time.perf_counter()
    relocalizer.places.catch_up(pipeline.keyframes, pipeline.keyframes.next_id)
    index_s = time.perf_counter() - started
    drives = {name: KittiSequence(args.data_root, name) for name in args.map_sequences}
    inside = []
    for name, i, truth in evenly(left_out, args.inside):
        inside.append({"sequence": name, "scan": i, **query(relocalizer, drives[name].scan(i)[:, :3], truth, args)})
        print(json.dumps(inside[-1]), flush=True)
    other = KittiSequence(args.data_root, args.outside_sequence)
    outside = []
    for i in evenly(list(range(len(other))), args.outside):
        outside.append(
            {"sequence": args.outside_sequence, "scan": i, **query(relocalizer, other.scan(i)[:, :3], None, args)}
        )
        print(json.dumps(outside[-1]), flush=True)
    walls = np.array([r["wall_s"] for r in inside + outside])
    cpus = np.array([r["cpu_s"] for r in inside + outside])
    summary = {
        "keyframes": int(pipeline.keyframes.next_id),
        "map_sequences": args.map_sequences,
        "outside_sequence": args.outside_sequence,
        "build_s": built_s,
        "index_s": index_s,
        "inside": len(inside),
        "success": sum(bool(r.get("correct")) for r in inside),
        "inside_wrong": sum(r["found"] and not r.get("correct") for r in inside),
        "outside": len(outside),
        "not_found": sum(not r["found"] for r in outside),
        "wall_s": {
            name: float(f(walls))
            for name, f in (("median", np.median), ("p95", lambda a: np.percentile(a, 95)), ("max", np.max))
        },
        "cpu_s_median": float(np.median(cpus)),
        "inside_wall_s_median": float(np.median([r["wall_s"] for r in inside])),
        "outside_wall_s_median": float(np.median([r["wall_s"] for r in outside])),
        "machine": f"{os.cpu_count()}-core {platform.machine()}, torch threads {_torch_threads()}",
        "load_average": {"start": load[0], "end": os.getloadavg()[0]},
    }
    return {"summary": summary, "inside": inside, "outside": outside}


def _torch_threads() -> int:
    import torch

    return torch.get_num_threads()


def markdown(result: dict) -> str:
    s = result["summary"]
    inside_cpu = float(np.median([r["cpu_s"] for r in result["inside"]]))
    wall = s["wall_s"]
    return "\n".join(
        [
            f"Torch threads: {s['machine'].split('torch threads ')[-1]}.\n",
            f"Map: {s['keyframes']} keyframes of the held-out drives {', '.join(s['map_sequences'])} (every scan but "
            "every 4th, true poses, each drive in a region of its own), Scan Context top-5 (descriptor distance <= "
            "0.5), PREDATOR with the shipped weights, prior-free acceptance. Built in "
            f"{s['build_s']:.0f} s; indexing it for relocalization (once, before the first query) {s['index_s']:.1f} s.\n",
            "| queries | count | result |",
            "| --- | --- | --- |",
            f"| in the map (left-out scans, 1-2 m from a keyframe) | {s['inside']} | success {s['success']} "
            f"({s['success'] / max(s['inside'], 1):.0%}) within 0.5 m / 2 deg; found at a wrong pose "
            f"{s['inside_wrong']} |",
            f'| outside (drive {s["outside_sequence"]}, another world) | {s["outside"]} | "not found" '
            f"{s['not_found']} ({s['not_found'] / max(s['outside'], 1):.0%}) |",
            "",
            f"Seconds per query (wall): median {wall['median']:.2f}, p95 {wall['p95']:.2f}, max {wall['max']:.2f} "
            f"(in-map median {s['inside_wall_s_median']:.2f}, outside median {s['outside_wall_s_median']:.2f}); "
            f"CPU time median {s['cpu_s_median']:.2f} s (both torch threads).\n",
            "Against the targets (issue 14): success >= 90 % "
            f'{"met" if s["success"] >= 0.9 * s["inside"] else "missed"}; "not found" outside '
            f"{'met' if s['not_found'] == s['outside'] else 'missed'}; <= 2 s per query on 2 cores for a 1000-keyframe "
            f"map {'met' if wall['median'] <= 2.0 else 'missed'}. An in-map query runs the PREDATOR encoder on the scan "
            "and on the keyframe it matches (whose encoding is then cached, up to keyframe.max_encodings) and one "
            f"registration: {inside_cpu:.1f} s of CPU time (median), so at least {inside_cpu / 2:.1f} s on 2 cores even "
            "unloaded. A query outside the map costs 0.05 s when no keyframe looks alike, and a registration per "
            "look-alike keyframe otherwise (up to top-5).",
        ]
    )


def command(
    data_root: Annotated[Path, typer.Option()] = Path("runs/data/synthetic_kitti"),
    map_sequences: Annotated[list[str], typer.Option(help="held-out drives")] = ("07", "08", "09"),
    outside_sequence: Annotated[str, typer.Option(help="a drive of another world (val split)")] = "06",
    query_every: Annotated[int, typer.Option(help="every N-th scan is left out of the map")] = 4,
    inside: Annotated[int, typer.Option(help="in-map queries, evenly over the left-out scans")] = 40,
    outside: Annotated[int, typer.Option(help="outside queries, evenly over the other drive")] = 20,
    max_error_m: Annotated[float, typer.Option()] = 0.5,
    max_error_deg: Annotated[float, typer.Option()] = 2.0,
    out: Annotated[Path | None, typer.Option(help="JSON with every query")] = None,
    write_markdown: Annotated[Path | None, typer.Option(help="replace '## Relocalization' here")] = None,
) -> int:
    report = Report("benchmark relocalization", given_argv(), prefix="nice -n 10 ")
    result = run(SimpleNamespace(**locals()))  # the options, as run() and query() read them
    print(json.dumps(result["summary"]))
    write_json(out, result)
    if write_markdown:
        report.write(write_markdown, "## Relocalization", report.section(markdown(result)), "relocalization", result)
    return 0


main = tool(command, lists=("--map-sequences",))


def readme_rows(data: dict) -> list[tuple[str, str, str]]:
    summary = data["summary"]
    inside = [query["wall_s"] for query in data["inside"]]
    return [
        (
            f"relocalization in a {summary['keyframes']}-keyframe map, no prior",
            f"{summary['success']}/{summary['inside']} in-map scans found within 0.5 m / 2 deg "
            f"({summary['inside_wrong']} at a wrong pose), {summary['not_found']}/{summary['outside']} scans of "
            f"another world not found; in-map queries {summary['inside_wall_s_median']:.2f} s median, "
            f"{max(inside):.2f} s max, the slowest query {summary['wall_s']['max']:.1f} s (2 cores, load "
            f"{summary['load_average']['start']:.1f})",
            link("Relocalization"),
        )
    ]
