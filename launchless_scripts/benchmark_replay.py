#!/usr/bin/env python3
"""Replay a bag with --fast --compare and write the numbers as the 'Replay' section of a Markdown file.

Example (the command behind docs/BENCHMARKS.md, section Replay):
  python launchless_scripts/benchmark_replay.py --method fpfh_ransac --write docs/BENCHMARKS.md
It runs `replay_bag bags/sample_drive --method M --compare --config config/replay_sample.yaml` and
reports loop-closure precision/recall, revisits found, transform errors, ATE and time per stage.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without install

from predator_ros.evaluation import table  # noqa: E402
from predator_ros.ros.replay import main as replay  # noqa: E402


def machine() -> str:
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, load average "
            f"{load} (1/5/15 min) at the end; shared with other jobs unless the load says otherwise")


def section(command: str, summary: dict, wall_s: float) -> str:
    evaluation, counts = summary["evaluation"] or {}, summary["counts"]
    events = evaluation.get("revisit_events", [])
    timings = summary["timings"]
    stages = {name: values["total_s"] for name, values in timings["pipeline"].items() if name != "verify"}
    stage_text = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in stages.items())
    compared = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in timings["comparison_total_s"].items())
    lines = [
        "## Replay", "",
        "The sample bag replayed with `replay_bag --fast --compare`: the primary method (*) drives the pose "
        "graph, the others verify the same candidates with the same acceptance checks (ICP/GICP without the "
        "inlier checks). Ground truth from `/kitti/ground_truth`; odometry = ground truth with the simulated "
        f"drift {summary['input']['odometry'].get('scale', 0):.0%} scale, "
        f"{summary['input']['odometry'].get('yaw_deg_per_m', 0)} deg/m heading. Revisit = keyframe pair within "
        "the search radius, beyond loop.min_travel/min_time_gap, with >= 10 % ground-truth overlap; correct = "
        "KITTI criteria (RTE < 2 m, RRE < 5 deg); recall over the verified revisit pairs.", "",
        f"Command: `{command}`  ", f"Machine: {machine()}  ", f"Run: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{wall_s:.0f} s wall", "",
        f"{counts['scans']} scans, {counts['keyframes']} keyframes, {counts['candidates']} candidates, "
        f"{counts['verified']} verified; {evaluation.get('revisit_pairs', 0)} revisit pairs in {len(events)} revisits "
        "(" + "; ".join(f"{e['source_ids'][0]}-{e['source_ids'][1]} -> {e['target_ids'][0]}-{e['target_ids'][1]}: "
                        f"{e['pairs']} pairs, overlap {e['overlap_min']:.2f}-{e['overlap_max']:.2f}" for e in events)
        + ")", "",
        "```", table(summary["methods"], summary["method"], evaluation.get("ate")), "```", "",
        f"Time: {stage_text}; registration by {summary['method']} "
        f"{timings['registration_total_s'].get('total', 0.0):.1f} s, by the compared methods {compared}.",
    ]
    return "\n".join(lines) + "\n"


def write_section(path: Path, body: str) -> None:
    """Replace the '## Replay' section of `path` (up to the next '## ') with `body`, or append it."""
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(r"^## Replay\n.*?(?=^## |\Z)", re.S | re.M)
    text = pattern.sub(lambda _: body + "\n", text) if pattern.search(text) else text.rstrip() + "\n\n" + body
    path.write_text(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", type=Path, default=ROOT / "bags" / "sample_drive")
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "replay_sample.yaml")
    parser.add_argument("--method", default="predator")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "benchmark_replay")
    parser.add_argument("--write", type=Path, help="write the result as the 'Replay' section of this Markdown file")
    args = parser.parse_args(argv)
    options = [str(args.bag), "--method", args.method, "--compare", "--config", str(args.config), "--out",
               str(args.out), "--no-progress"]
    start = time.perf_counter()
    code = replay(options)
    if code != 0:
        return code
    summary = json.loads((args.out / "summary.json").read_text())
    command = "python launchless_scripts/benchmark_replay.py " + " ".join(argv or sys.argv[1:])
    body = section(command.strip(), summary, time.perf_counter() - start)
    if args.write:
        write_section(args.write, body)
        print(f"wrote the Replay section of {args.write}")
    else:
        print(body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
