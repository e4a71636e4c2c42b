"""Replay bags with --fast and write the numbers as sections of a Markdown file.

Examples (the commands behind docs/BENCHMARKS.md, sections Replay and Drift sweep):
  predator-ros benchmark replay --method predator --write docs/BENCHMARKS.md
  predator-ros benchmark replay --sweep runs/bags/test07 runs/bags/test09 --write docs/BENCHMARKS.md
The first runs `replay_bag bags/sample_drive --method M --compare --config config/replay_sample.yaml` and
reports loop-closure precision/recall, revisits found, transform errors, ATE and time per stage. The sweep
replays each bag with each method driving its own pose graph, under simulated odometry drift of 0, 1, 3
and 5 % scale error with a matching heading drift (DRIFT_YAW_PER_SCALE deg/m per unit of scale error:
3 % comes with 0.1 deg/m), with the defaults of the node.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from predator_ros.benchmarks.results import store, write_section
from predator_ros.evaluation import table
from predator_ros.replay.command import main as replay
from predator_ros.share import SAMPLE_BAG, SAMPLE_CONFIG


def machine() -> str:
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, load average "
        f"{load} (1/5/15 min) at the end; shared with other jobs unless the load says otherwise"
    )


def section(command: str, summary: dict, wall_s: float) -> str:
    evaluation, counts = summary["evaluation"] or {}, summary["counts"]
    events = evaluation.get("revisit_events", [])
    timings = summary["timings"]
    stages = {name: values["total_s"] for name, values in timings["pipeline"].items() if name != "verify"}
    stage_text = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in stages.items())
    compared = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in timings["comparison_total_s"].items())
    lines = [
        "## Replay",
        "",
        "The sample bag replayed with `replay_bag --fast --compare`: the primary method (*) drives the pose "
        "graph (PREDATOR with ICP from the prior as its second hypothesis), the others verify the same "
        "candidates alone with the same acceptance (ICP judged as started at the prior). Ground truth from "
        "`/kitti/ground_truth`; odometry = ground truth with the simulated "
        f"drift {summary['input']['odometry'].get('scale', 0):.0%} scale, "
        f"{summary['input']['odometry'].get('yaw_deg_per_m', 0)} deg/m heading. Revisit = keyframe pair >= 50 m "
        "apart along the path with >= 10 % ground-truth overlap (whatever the loop parameters); correct = "
        "KITTI criteria (RTE < 2 m, RRE < 5 deg); recall over the verified revisit pairs.",
        "",
        f"Command: `{command}`  ",
        f"Machine: {machine()}  ",
        f"Run: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {wall_s:.0f} s wall",
        "",
        f"{counts['scans']} scans, {counts['keyframes']} keyframes, {counts['candidates']} candidates, "
        f"{counts['verified']} verified; {evaluation.get('revisit_pairs', 0)} revisit pairs in {len(events)} revisits "
        "("
        + "; ".join(
            f"{e['source_ids'][0]}-{e['source_ids'][1]} -> {e['target_ids'][0]}-{e['target_ids'][1]}: "
            f"{e['pairs']} pairs, overlap {e['overlap_min']:.2f}-{e['overlap_max']:.2f}"
            for e in events
        )
        + ")",
        "",
        "```",
        table(summary["methods"], summary["method"], evaluation.get("ate")),
        "```",
        "",
        f"Time: {stage_text}; registration by {summary['method']} "
        f"{timings['registration_total_s'].get('total', 0.0):.1f} s, by the compared methods {compared}.",
    ]
    return "\n".join(lines) + "\n"


DRIFT_YAW_PER_SCALE = 0.1 / 0.03
SWEEP_DRIFTS = (0.0, 0.01, 0.03, 0.05)
SWEEP_METHODS = ("predator", "icp", "fpfh_ransac")
NEAR_EVENT_M = 25.0  # revisit events that come this close (ground truth): within the default search radius


def sweep(bags: list[Path], drifts, methods, out: Path, resume: bool = False, reevaluate: bool = False) -> list[dict]:
    """One fast replay per bag, drift and method (each driving its own pose graph); their summaries' numbers.
    `resume` keeps the runs that already have a complete summary.json; `reevaluate` judges those again
    (after a change of the evaluation's definitions) instead of replaying them."""
    rows = []
    for bag in bags:
        for drift in drifts:
            for method in methods:
                run = out / f"{bag.name}_{drift:.2f}_{method}"
                options = [
                    str(bag),
                    "--method",
                    method,
                    "--drift",
                    f"{drift},{drift * DRIFT_YAW_PER_SCALE:.4f}",
                    "--out",
                    str(run),
                    "--no-progress",
                    "--no-plots",
                ]
                done = (
                    resume
                    and (run / "summary.json").is_file()
                    and json.loads((run / "summary.json").read_text()).get("status", {}).get("complete")
                )
                if done and reevaluate:
                    from predator_ros.replay.reevaluate import reevaluate as judge_again

                    try:
                        judge_again(run, bag)
                    except Exception as error:  # e.g. an output bag cut short: replay that run again
                        print(f"{run}: cannot re-evaluate ({error!r}); replaying it", flush=True)
                        done = False
                if not done and replay(options) != 0:
                    raise SystemExit(f"replay failed: {' '.join(options)}")
                summary = json.loads((run / "summary.json").read_text())
                metrics = summary["evaluation"]["methods"][method]
                near = sum(e["closest_m"] <= NEAR_EVENT_M for e in summary["evaluation"]["revisit_events"])
                rows.append(
                    {
                        "bag": bag.name,
                        "drift": drift,
                        "method": method,
                        **metrics,
                        "near_events": near,
                        "candidates": summary["counts"]["candidates"],
                        "wall_s": summary["wall_time_s"],
                        **{f"ate_{k}": v for k, v in summary["evaluation"]["ate"].items()},
                    }
                )
                print(
                    f"{bag.name} drift {drift:.0%} {method}: {metrics['correct']}/{metrics['accepted']} correct, "
                    f"{metrics['revisit_events_found']}/{metrics['revisit_events']} revisits, ATE "
                    f"{rows[-1]['ate_odometry_rmse_m']:.2f} -> {rows[-1]['ate_corrected_rmse_m']:.2f} m",
                    flush=True,
                )
    return rows


def sweep_section(command: str, rows: list[dict]) -> str:
    lines = [
        "## Drift sweep",
        "",
        "Held-out drives of this repository's generator (07: rural, an unseen style; 09: industrial), converted "
        "with `kitti_to_bag.py` and replayed with `replay_bag --fast --drift SCALE,YAW` at the node's defaults; "
        f"the heading drift matches the scale error ({DRIFT_YAW_PER_SCALE:.2f} deg/m per unit: 3 % comes with "
        "0.1 deg/m). Each method drives its own pose graph. Revisit events: passes through a known place "
        "with >= 10 % ground-truth overlap, >= 50 m travelled and a path at least twice the distance between "
        "the keyframes (whatever the loop parameters); closed = at least one correct loop accepted in it; "
        "correct = RTE < 2 m and RRE < 5 deg. Events that never come within "
        f"{NEAR_EVENT_M:.0f} m (the default loop.search_radius) are counted as missed; their number is given "
        "apart.",
        "",
        f"Command: `{command}`  ",
        f"Machine: {machine()}  ",
        f"Run: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, replays {sum(r['wall_s'] for r in rows):.0f} s "
        "wall in all",
        "",
        "| drive | drift | method | candidates | verified | accepted | correct | false | revisit events closed "
        f"| of them within {NEAR_EVENT_M:.0f} m | ATE before m | ATE after m |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['bag']} | {r['drift']:.0%} | {r['method']} | {r['candidates']} | {r['verified']} | "
            f"{r['accepted']} | {r['correct']} | {r['false_positives']} | "
            f"{r['revisit_events_found']}/{r['revisit_events']} | {r['near_events']} | "
            f"{r['ate_odometry_rmse_m']:.2f} | "
            f"{r['ate_corrected_rmse_m']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bag", type=Path, default=SAMPLE_BAG)
    parser.add_argument("--config", type=Path, default=SAMPLE_CONFIG)
    parser.add_argument("--method", default="predator")
    parser.add_argument("--out", type=Path, default=Path("runs") / "benchmark_replay")
    parser.add_argument("--drift", default="0.02,0.02", help="simulated drift of the Replay section's run")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="Replay run: a mapping parameter (repeatable)"
    )
    parser.add_argument("--sweep", type=Path, nargs="+", help="bags of the drift sweep (instead of the Replay run)")
    parser.add_argument("--drifts", type=float, nargs="+", default=list(SWEEP_DRIFTS))
    parser.add_argument("--methods", nargs="+", default=list(SWEEP_METHODS))
    parser.add_argument("--resume", action="store_true", help="sweep: keep the runs already complete in --out")
    parser.add_argument(
        "--reevaluate",
        action="store_true",
        help="sweep with --resume: judge the kept runs again against ground truth (no replay)",
    )
    parser.add_argument("--write", type=Path, help="write the result as a section of this Markdown file")
    args = parser.parse_args(argv)
    command = "predator-ros benchmark replay " + " ".join(argv or sys.argv[1:])
    start = time.perf_counter()
    if args.sweep:
        rows = sweep(args.sweep, args.drifts, args.methods, args.out, args.resume, args.reevaluate)
        (args.out / "sweep.json").write_text(json.dumps(rows, indent=1))
        body = sweep_section(command.strip(), rows)
        if args.write:
            write_section(args.write, *body.split("\n", 1))
            store("drift_sweep", rows, args.write)
        print(body)
        return 0
    options = [
        str(args.bag),
        "--method",
        args.method,
        "--compare",
        "--config",
        str(args.config),
        "--out",
        str(args.out),
        "--no-progress",
        "--drift",
        args.drift,
        *(option for item in args.set for option in ("--set", item)),
    ]
    code = replay(options)
    if code != 0:
        return code
    summary = json.loads((args.out / "summary.json").read_text())
    body = section(command.strip(), summary, time.perf_counter() - start)
    if args.write:
        write_section(args.write, *body.split("\n", 1))
        evaluation = summary["evaluation"]
        kept = args.write.parent / "data" / "replay.json"  # one entry per drift and --set: the demo's runs
        runs = json.loads(kept.read_text()) if kept.is_file() else {}
        key = " ".join([args.drift, *args.set])
        store("replay", {**runs, key: {"methods": evaluation["methods"], "ate": evaluation["ate"]}}, args.write)
        print(f"wrote the Replay section of {args.write}")
    else:
        print(body)
    return 0
