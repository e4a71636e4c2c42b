"""Replay a generated 10 Hz LiDAR drive in real time into a `registrar` process and report whether
it kept up: per-scan callback time, scan-to-/tf latency, per-candidate verification time and
candidate latency (queue wait + verification), median and p95, plus drops. How it measures:
predator_ros/benchmarks/node.py.

Example (the command behind the numbers in docs/BENCHMARKS.md, section Node):
    predator-ros benchmark node --scans 300 --method fpfh_ransac --write docs/BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

from predator_ros.benchmarks.node import (
    ODOMETRY_HOLD_S,
    PERIOD_S,
    NodeBenchmarkConfig,
    NodeBenchmarkRun,
    run_node_benchmark,
)
from predator_ros.benchmarks.results import write_section

# Stages of the scan thread, as the pipeline times them (mapping/pipeline.py).
SCAN_STAGES = (
    ("odometry", "odometry"),
    ("voxelise", "keyframe voxelising"),
    ("place_recognition", "place description"),
    ("candidates", "candidate search"),
)


def _ms(stats: dict, stage: str) -> str:
    timing = stats.get("timings", {}).get(stage)
    if not timing:
        return "n/a"
    return f"{1e3 * timing['median_s']:.0f} / {1e3 * timing['p95_s']:.0f} ms (n={timing['count']})"


def report(args, run: NodeBenchmarkRun) -> str:
    stats, node, latencies, published = run.stats, run.stats.get("node", {}), run.latencies, run.published
    counts, dropped = stats.get("counts", {}), stats.get("dropped", {})
    scan_p95 = stats.get("timings", {}).get("scan_callback", {}).get("p95_s", np.inf)
    lost = {k: v for k, v in dropped.items() if k.startswith(("queue_full", "no_odometry", "odometry_gap"))}
    behind = [
        text
        for failed, text in (
            (
                node.get("clouds_received") != published,
                f"{node.get('clouds_received')} of {published} scans reached the node",
            ),
            (len(latencies) != published, f"{len(latencies)} of {published} scans answered on /tf"),
            (scan_p95 >= PERIOD_S, f"scan callback p95 {1e3 * scan_p95:.0f} ms >= the 100 ms scan period"),
            (bool(lost), f"dropped {lost}"),
        )
        if failed
    ]
    odometry = "KISS-ICP in the node" if args.kiss_icp else f"odometry topic (odometry.hold_time {ODOMETRY_HOLD_S} s)"
    lines = [
        f"- Command: `predator-ros benchmark node {' '.join(args.argv)}`",
        f"- Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f} at the end (shared with other jobs), Python {platform.python_version()}",
        f"- Drive: {published} scans at 10 Hz, {args.beams}-beam LiDAR (~{run.points_per_scan} points/scan), "
        f"{run.revisits} revisit events, seed {args.seed}; {odometry}; verification `{args.method}`",
        "",
        "| measure | median / p95 |",
        "| --- | --- |",
        f"| scan callback (backlog wait, decode, odometry, keyframe, candidates) | {_ms(stats, 'scan_callback')} |",
        *(
            f"| - of which {what} | {_ms(stats, stage)} |"
            for stage, what in SCAN_STAGES
            if stats.get("timings", {}).get(stage)
        ),
        f"| odometry-edge ICP per keyframe (verification worker) | {_ms(stats, 'odometry_edge')} |",
        f"| scan published -> its map -> odom on /tf | {1e3 * np.median(latencies):.0f} / "
        f"{1e3 * np.percentile(latencies, 95):.0f} ms (n={len(latencies)}) |"
        if len(latencies)
        else "| /tf | none |",
        f"| verification per candidate (`{args.method}`) | {_ms(stats, 'verify')} |",
        f"| PREDATOR encoding per keyframe | {_ms(stats, 'encode')} |" if args.method == "predator" else None,
        f"| candidate latency (queue wait + verification) | {_ms(stats, 'candidate_latency')} |",
        "",
        f"Counts: {published} scans published, {node.get('clouds_received')} received (odometry: "
        f"{node.get('odometry_received')}), {counts.get('keyframes', 0)} "
        f"keyframes, {counts.get('candidates', 0)} candidates, {counts.get('verified', 0)} verified, "
        f"{counts.get('accepted', 0)} accepted; dropped {dropped or 'nothing'}; queue drained {run.drain_s:.1f} s "
        f"after the last scan.",
        "**Kept up: yes** (every scan reached the node and was processed within the scan period; no scan or "
        "candidate dropped)"
        if not behind
        else f"**Kept up: no**: {'; '.join(behind)}.",
    ]
    return "\n".join(line for line in lines if line is not None) + "\n"


NODE_INTRO = "A generated drive replayed in real time into the `registrar` (predator-ros benchmark node)."


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=300, help="scans replayed at 10 Hz (default 300 = 30 s)")
    parser.add_argument("--beams", type=int, default=32, choices=[64, 32, 16], help="LiDAR preset (default 32)")
    parser.add_argument("--seed", type=int, default=3, help="world and drive seed")
    parser.add_argument("--revisits", type=int, default=2, help="revisit events the drive must have (default 2)")
    parser.add_argument("--method", default="fpfh_ransac", choices=["predator", "fpfh_ransac", "icp", "gicp"])
    parser.add_argument("--kiss-icp", action="store_true", help="no odometry topic: the node runs KISS-ICP")
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="another registrar parameter, e.g. loop.max_candidates:=1 (repeatable)",
    )
    parser.add_argument("--drain-timeout", type=float, default=120.0, help="max wait for the queue after the drive")
    parser.add_argument("--write", type=Path, help="write the result as the 'Node' section of this Markdown file")
    args = parser.parse_args(argv)
    args.argv = sys.argv[1:] if argv is None else argv
    run = run_node_benchmark(
        NodeBenchmarkConfig(
            args.scans, args.beams, args.seed, args.revisits, args.method, args.kiss_icp, args.param, args.drain_timeout
        )
    )
    body = report(args, run)
    print(body)
    if args.write:
        odometry = "KISS-ICP odometry" if args.kiss_icp else "odometry topic"
        title = ", ".join([f"`{args.method}`", odometry, f"{args.beams} beams", *(f"`{p}`" for p in args.param)])
        if "\n## Node\n" not in (args.write.read_text() if args.write.is_file() else ""):
            write_section(args.write, "## Node", NODE_INTRO)  # the section's reading, once written, stays
        write_section(args.write, f"### {title}", body, parent="## Node")
        print(f"wrote the Node section of {args.write}")
    return 0
