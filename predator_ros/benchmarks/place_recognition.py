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

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from predator_ros.benchmarks.results import Report, link, write_json
from predator_ros.evaluation.place_recognition import (
    KS,
    Drive,
    calibrated_odometry,
    pair_drift,
    ranked_candidates,
    recall,
)
from predator_ros.mapping.config import LoopConfig
from predator_ros.tool import given_argv, tool, values

DRIFTS = ("0", "3", "10", "unbounded")
METHODS = ("radius", "scan_context", "map_closures")


def markdown(rows: list[dict], costs: dict, summary: dict) -> str:
    lines = [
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


def command(
    data_root: Annotated[Path, typer.Option()] = Path("runs/data/synthetic_kitti"),
    sequences: Annotated[list[str], typer.Option()] = ("07", "08", "09"),
    methods: Annotated[list[str], typer.Option()] = METHODS,
    drifts: Annotated[list[str], typer.Option(help="percent, or unbounded")] = DRIFTS,
    local_map: Annotated[
        int, typer.Option(help="keyframes stacked per descriptor")
    ] = LoopConfig().place_recognition_local_map,
    min_overlap: Annotated[float, typer.Option()] = 0.1,
    min_travel: Annotated[float, typer.Option()] = 50.0,
    max_distance: Annotated[
        float,
        typer.Option(help="true revisits lie within this distance (m): farther back on a straight road is no loop"),
    ] = 30.0,
    voxel_size: Annotated[float, typer.Option()] = 0.3,
    max_scans: Annotated[int | None, typer.Option(help="only the first N scans of each sequence")] = None,
    out: Annotated[Path | None, typer.Option(help="JSON with every number")] = None,
    write_markdown: Annotated[Path | None, typer.Option(help="replace '## Place recognition' here")] = None,
) -> int:
    report = Report("benchmark place-recognition", given_argv(), prefix="nice -n 10 ")
    methods, drifts = values(methods, METHODS, "--methods"), values(drifts, DRIFTS, "--drifts")
    drives = [Drive(data_root, s, voxel_size, max_scans) for s in sequences]
    revisits = [d.revisits(min_travel, min_overlap, max_distance) for d in drives]
    rows, timings = [], {m: [] for m in methods}
    for drift in drifts:
        odometry = [
            None if drift == "unbounded" else calibrated_odometry(d, v, float(drift) / 100)
            for d, v in zip(drives, revisits)
        ]
        ranked_by = {}
        for method in methods + (
            ["radius + scan_context"] if {"radius", "scan_context"} <= set(methods) else []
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
        "min_overlap": min_overlap,
        "min_travel": min_travel,
        "max_distance": max_distance,
    }
    print(json.dumps({"summary": summary, "costs": costs}))
    result = {"summary": summary, "rows": rows, "costs": costs, "machine": report.machine()}
    write_json(out, result)
    if write_markdown:
        text = report.section(markdown(rows, costs, summary))
        report.write(write_markdown, "## Place recognition", text, "place_recognition", result)
    return 0


main = tool(command, lists=("--sequences", "--methods", "--drifts"))


def readme_rows(data: dict) -> list[tuple[str, str, str]]:
    scan_context = [row for row in data["rows"] if row["method"] == "scan_context"]
    worst = min(row["all"][1] for row in scan_context)  # recall@5 at the worst drift level, no prior included
    cost_ms = data["costs"]["scan_context"][4][0]  # total CPU time, median
    return [
        (
            "place recognition: a true revisit in the top 5",
            f"{worst:.2f} of revisit keyframes at any drift (no prior included), {cost_ms:.0f} ms CPU per keyframe",
            link("Place recognition"),
        )
    ]
