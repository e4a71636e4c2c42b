"""Place-recognition benchmark: is a true revisit among the top-k loop candidates, against odometry drift?

    nice -n 10 predator-ros benchmark place-recognition \
        --out runs/benchmark_place_recognition.json --write-markdown docs/BENCHMARKS.md

Keyframes are taken along each held-out drive as the pipeline takes them (every 1.5 m or 15 deg), with
voxelised clouds (0.3 m). A revisit keyframe has at least one true revisit: an earlier keyframe at
least `--min-travel` back along the path, and twice their distance, whose cloud overlaps it by >=
`--min-overlap` under the true pose (Eq. 1 of PREDATOR, tolerance 1.5 voxels), within `--max-distance`
(as the replay's evaluation: 50 m). It is opposite-direction when the best-overlapping
true revisit was driven more than 90 deg the other way. Recall@k: the share of revisit keyframes
with a true revisit among the first k candidates, each source gated like the pipeline (min travel);
also by the distance to the nearest true revisit and by the best overlap (recall@5), and per revisit event
(the replay's grouping): proposed when a keyframe of it has one of its revisits among the first 3
candidates of a source (loop.max_candidates, loop.place_recognition_top_k). The radius search here
is `--search-radius` around the drifted odometry, without the pipeline's growth since the last loop.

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

import typer

from predator_ros.benchmarks.results import Report, link, write_json
from predator_ros.evaluation.loops import REVISIT_MAX_DISTANCE
from predator_ros.evaluation.place_recognition import DISTANCE_BINS, OVERLAP_BINS, Drive, evaluate
from predator_ros.mapping.config import LoopConfig
from predator_ros.tool import chosen, given_argv, tool

DRIFTS = ("0", "3", "10", "unbounded")
METHODS = ("radius", "scan_context", "map_closures")


def markdown(rows: list[dict], costs: dict, summary: dict) -> str:
    lines = [
        f"Drives: {summary['drives']}. Revisit keyframes: {summary['revisits']} "
        f"({summary['opposite']} opposite-direction), a true revisit = ground-truth overlap >= "
        f"{summary['min_overlap']:.0%}, >= {summary['min_travel']:.0f} m travelled and <= "
        f"{summary['max_distance']:.0f} m apart (and a path twice that). Radius search: "
        f"{summary['search_radius']:.0f} m around the drifted odometry. Recall@k = share of "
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
        "Recall@5 by the distance to the nearest true revisit and by the best ground-truth overlap "
        "(hits / revisit keyframes):\n",
        "| source | drift | "
        + " | ".join(f"{a:.0f}-{b:.0f} m" for a, b in zip(DISTANCE_BINS[:-1], DISTANCE_BINS[1:]))
        + " | "
        + " | ".join(
            f"{a:.0%}-{b:.0%}" if b <= 1 else f"> {a:.0%}" for a, b in zip(OVERLAP_BINS[:-1], OVERLAP_BINS[1:])
        )
        + " | revisit events proposed | missed events (drive: nearest m, best overlap) |",
        "| --- | --- |" + " --- |" * (len(DISTANCE_BINS) + len(OVERLAP_BINS) - 2) + " --- | --- |",
    ]
    for r in rows:
        events = [(name, e) for name, drive in r["events"].items() for e in drive]
        missed = [f"{name}: {e['nearest_m']:.1f}, {e['best_overlap']:.0%}" for name, e in events if not e["proposed"]]
        lines.append(
            f"| {r['method']} | {r['drift']}{'' if r['drift'] == 'unbounded' else ' %'} | "
            + " | ".join(f"{h}/{n}" if n else "-" for h, n in r["by_distance"] + r["by_overlap"])
            + f" | {sum(e['proposed'] for _, e in events)}/{len(events)} | {'; '.join(missed) or '-'} |"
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
    sequences: Annotated[list[str], typer.Option()] = ("07", "08", "09", "16"),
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
    ] = REVISIT_MAX_DISTANCE,
    search_radius: Annotated[
        float, typer.Option(help="the radius search's radius (m), around the drifted odometry")
    ] = LoopConfig().search_radius,
    other_radii: Annotated[
        list[float], typer.Option(help="also the radius search at these radii (m), e.g. an earlier default")
    ] = (25.0,),
    voxel_size: Annotated[float, typer.Option()] = 0.3,
    max_scans: Annotated[int | None, typer.Option(help="only the first N scans of each sequence")] = None,
    out: Annotated[Path | None, typer.Option(help="JSON with every number")] = None,
    write_markdown: Annotated[Path | None, typer.Option(help="replace '## Place recognition' here")] = None,
) -> int:
    report = Report("benchmark place-recognition", given_argv(), prefix="nice -n 10 ")
    methods, drifts = chosen(methods, METHODS, "--methods"), chosen(drifts, DRIFTS, "--drifts")
    drives = [Drive(data_root, s, voxel_size, max_scans) for s in sequences]
    revisits = [d.revisits(min_travel, min_overlap, max_distance) for d in drives]
    config = LoopConfig(
        place_recognition_local_map=local_map,
        search_radius=search_radius,
        max_search_radius=max(search_radius, LoopConfig().max_search_radius),
    )
    rows, costs = evaluate(drives, revisits, methods, drifts, config, min_travel, tuple(other_radii))
    summary = {
        "drives": ", ".join(f"{d.name} ({len(d.clouds)} keyframes, {d.travelled[-1]:.0f} m)" for d in drives),
        "revisits": sum(len(v) for v in revisits),
        "opposite": sum(r.opposite for v in revisits for r in v.values()),
        "min_overlap": min_overlap,
        "min_travel": min_travel,
        "max_distance": max_distance,
        "search_radius": search_radius,
    }
    print(json.dumps({"summary": summary, "costs": costs}))
    result = {"summary": summary, "rows": rows, "costs": costs, "machine": report.machine()}
    write_json(out, result)
    if write_markdown:
        text = report.section(markdown(rows, costs, summary))
        report.write(write_markdown, "## Place recognition", text, "place_recognition", result)
    return 0


main = tool(command, lists=("--sequences", "--methods", "--drifts", "--other-radii"))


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
