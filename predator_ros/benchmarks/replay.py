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

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.benchmarks.results import Report, link
from predator_ros.evaluation import table
from predator_ros.mapping.config import LoopConfig
from predator_ros.replay.command import main as replay
from predator_ros.share import SAMPLE_BAG, SAMPLE_CONFIG
from predator_ros.tool import given_argv, tool


def section(report: Report, summary: dict, wall_s: float) -> str:
    evaluation, counts = summary["evaluation"] or {}, summary["counts"]
    events = evaluation.get("revisit_events", [])
    timings = summary["timings"]
    stages = {name: values["total_s"] for name, values in timings["pipeline"].items() if name != "verify"}
    stage_text = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in stages.items())
    compared = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in timings["comparison_total_s"].items())
    intro = (
        "The sample bag replayed with `replay_bag --fast --compare`: the primary method (*) drives the pose "
        "graph (PREDATOR with ICP from the prior as its second hypothesis), the others verify the same "
        "candidates alone with the same acceptance (ICP judged as started at the prior). Ground truth from "
        "`/kitti/ground_truth`; odometry = ground truth with the simulated "
        f"drift {summary['input']['odometry'].get('scale', 0):.0%} scale, "
        f"{summary['input']['odometry'].get('yaw_deg_per_m', 0)} deg/m heading. Revisit = keyframe pair >= 50 m "
        "apart along the path with >= 10 % ground-truth overlap (whatever the loop parameters); correct = "
        "KITTI criteria (RTE < 2 m, RRE < 5 deg); recall over the verified revisit pairs."
    )
    lines = [
        f"Wall time {wall_s:.0f} s.",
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
    return report.section("\n".join(lines), intro)


DRIFT_YAW_PER_SCALE = 0.1 / 0.03
SWEEP_DRIFTS = (0.0, 0.01, 0.03, 0.05)
SWEEP_METHODS = ("predator", "icp", "fpfh_ransac")
NEAR_EVENT_M = (
    LoopConfig().search_radius
)  # revisit events that come this close (ground truth): within the default radius


def sweep(bags: list[Path], drifts, methods, out: Path, resume: bool = False, reevaluate: bool = False) -> list[dict]:
    """One fast replay per bag, drift and method (each driving its own pose graph); their summaries' numbers.
    `resume` keeps the runs that already have a complete summary.json; `reevaluate` judges those again
    (after a change of the evaluation's definitions) instead of replaying them."""
    rows = []
    for bag in bags:
        for drift in drifts:
            for method in methods:
                run = out / f"{bag.name}_{drift:.2f}_{method}"
                options = [str(bag), "--method", method, "--drift", f"{drift},{drift * DRIFT_YAW_PER_SCALE:.4f}"]
                options += ["--out", str(run), "--no-progress", "--no-plots"]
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


def sweep_section(report: Report, rows: list[dict]) -> str:
    intro = (
        "Held-out drives of this repository's generator (07: rural, an unseen style; 09: industrial), converted "
        "with `kitti_to_bag.py` and replayed with `replay_bag --fast --drift SCALE,YAW` at the node's defaults; "
        f"the heading drift matches the scale error ({DRIFT_YAW_PER_SCALE:.2f} deg/m per unit: 3 % comes with "
        "0.1 deg/m). Each method drives its own pose graph. Revisit events: passes through a known place "
        "with >= 10 % ground-truth overlap, >= 50 m travelled and a path at least twice the distance between "
        "the keyframes (whatever the loop parameters); closed = at least one correct loop accepted in it; "
        "correct = RTE < 2 m and RRE < 5 deg. Events that never come within "
        f"{NEAR_EVENT_M:.0f} m (the default loop.search_radius) are counted as missed; their number is given "
        "apart."
    )
    lines = [
        f"Replays {sum(r['wall_s'] for r in rows):.0f} s wall in all.",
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
    return report.section("\n".join(lines), intro)


def command(
    bag: Annotated[Path, typer.Option()] = SAMPLE_BAG,
    config: Annotated[Path, typer.Option()] = SAMPLE_CONFIG,
    method: Annotated[str, typer.Option()] = "predator",
    out: Annotated[Path, typer.Option()] = Path("runs") / "benchmark_replay",
    drift: Annotated[str, typer.Option(help="simulated drift of the Replay section's run")] = "0.02,0.02",
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", metavar="KEY=VALUE", help="Replay run: a mapping parameter (repeatable)"),
    ] = None,
    sweep_bags: Annotated[
        list[Path] | None, typer.Option("--sweep", help="bags of the drift sweep (instead of the Replay run)")
    ] = None,
    drifts: Annotated[list[float], typer.Option()] = SWEEP_DRIFTS,
    methods: Annotated[list[str], typer.Option()] = SWEEP_METHODS,
    resume: Annotated[bool, typer.Option("--resume", help="sweep: keep the runs already complete in --out")] = False,
    reevaluate: Annotated[
        bool,
        typer.Option(
            "--reevaluate", help="sweep with --resume: judge the kept runs again against ground truth (no replay)"
        ),
    ] = False,
    write: Annotated[Path | None, typer.Option(help="write the result as a section of this Markdown file")] = None,
) -> int:
    report = Report("benchmark replay", given_argv())
    start, settings = time.perf_counter(), set_ or []
    if sweep_bags:
        rows = sweep(sweep_bags, drifts, methods, out, resume, reevaluate)
        (out / "sweep.json").write_text(json.dumps(rows, indent=1))
        text = sweep_section(report, rows)
        if write:
            report.write(write, "## Drift sweep", text, "drift_sweep", rows)
        print(text)
        return 0
    options = [str(bag), "--method", method, "--compare", "--config", str(config), "--out", str(out)]
    options += ["--no-progress", "--drift", drift, *(option for item in settings for option in ("--set", item))]
    code = replay(options)
    if code != 0:
        return code
    summary = json.loads((out / "summary.json").read_text())
    text = section(report, summary, time.perf_counter() - start)
    if write:
        evaluation = summary["evaluation"]
        kept = write.parent / "data" / "replay.json"  # one entry per drift and --set: the demo's runs
        runs = json.loads(kept.read_text()) if kept.is_file() else {}
        runs[" ".join([drift, *settings])] = {"methods": evaluation["methods"], "ate": evaluation["ate"]}
        report.write(write, "## Replay", text, "replay", runs)
    else:
        print(text)
    return 0


main = tool(command, lists=("--sweep", "--drifts", "--methods"))


def sweep_readme_rows(rows: list[dict]) -> list[tuple[str, str, str]]:
    bags, drifts = sorted({row["bag"] for row in rows}), sorted({row["drift"] for row in rows})
    predator = [row for row in rows if row["method"] == "predator"]
    icp = [row for row in rows if row["method"] == "icp" and row["drift"] >= 0.03]
    at_3 = [row for row in predator if row["drift"] == 0.03]
    ate = " and ".join(f"{row['ate_odometry_rmse_m']:.1f} -> {row['ate_corrected_rmse_m']:.2f} m" for row in at_3)
    events = sum(row["revisit_events_found"] for row in at_3), sum(row["revisit_events"] for row in at_3)
    text = (
        f"PREDATOR: {sum(r['false_positives'] for r in predator)} false loops in "
        f"{sum(r['accepted'] for r in predator)} accepted; at 3 %: revisit events closed {events[0]}/{events[1]},"
        f" ATE {ate}"
    )
    if icp:
        false = [row["false_positives"] for row in icp]
        text += (
            f". ICP from the prior: {min(false)}-{max(false)} false loops per run from 3 % on"
            if max(false)
            else ". ICP from the prior: no false loop either (the re-measured odometry edges keep its prior good)"
        )
    levels = "/".join(f"{100 * d:g}" for d in drifts)
    return [
        (
            f"drift sweep, {len(bags)} drives, {levels} % drift, each method its own pose graph",
            text,
            link("Drift sweep"),
        )
    ]


def readme_rows(runs: dict) -> list[tuple[str, str, str]]:
    rows = []
    for key, run in sorted(runs.items()):  # "SCALE,YAW_DEG_PER_M [KEY=VALUE ...]": drift and --set of the run
        drift, *settings = key.split(" ")
        methods, ate = run["methods"], run["ate"]
        ours, icp = methods["predator"], methods.get("icp")
        text = (
            f"PREDATOR {ours['correct']}/{ours['verified']} correct, {ours['revisit_events_found']}/"
            f"{ours['revisit_events']} revisits, ATE {ate['odometry_rmse_m']:.2f} -> {ate['corrected_rmse_m']:.2f} m"
        )
        if icp is not None:
            text += f"; ICP from the prior {icp['correct']}/{icp['verified']}"
        scale, yaw = (float(v) for v in drift.split(","))
        label = f"sample bag (`make demo`), odometry drift {100 * scale:g} % and {yaw:g} deg/m"
        rows.append((label + "".join(f", `{setting}`" for setting in settings), text, link("Replay")))
    return rows
