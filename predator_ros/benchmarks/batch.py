"""`predator-ros benchmark batch`: throughput of run_batch with 1 and 2 workers (docs/BENCHMARKS.md#batch-on-ray).

The input is one bag cut into --parts sessions of consecutive scans (split_bag): each part is a drive
of its own, and the revisits of the whole drive become loops between the parts. Each worker count is
run once on Ray, after the serial run (workers=1, no Ray) whose loops every Ray run must equal.
"""

from __future__ import annotations

import bisect
import heapq
import os
import shutil
import sys
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.batch import BatchSettings, run_batch
from predator_ros.benchmarks.results import Report, link
from predator_ros.tool import given_argv, tool

SECTION = "Batch on Ray"


def split_bag(bag: Path, out_dir: Path, parts: int, points_topic: str = "/velodyne_points") -> list[Path]:
    """`parts` bags of consecutive scans of `bag`, every topic cut at the same stamps; messages older than
    the first scan (e.g. /tf_static) go into every part."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    from predator_ros.bags.typestore import kilted_typestore

    with Reader(bag) as reader:
        connections = {c.id: c for c in reader.connections}
        messages = [(connection.id, stamp, bytes(raw)) for connection, stamp, raw in reader.messages()]
    scans = sorted(stamp for cid, stamp, _ in messages if connections[cid].topic == points_topic)
    cuts = [scans[len(scans) * k // parts] for k in range(1, parts)]
    typestore, paths = kilted_typestore(), []
    for part in range(parts):
        path = out_dir / f"{Path(bag).name}_part{part}"
        if path.exists():
            shutil.rmtree(path)  # a previous run's
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        written = {}
        for cid, stamp, raw in messages:
            if bisect.bisect_right(cuts, stamp) == part or stamp < scans[0]:
                if cid not in written:
                    c = connections[cid]
                    written[cid] = writer.add_connection(
                        c.topic, c.msgtype, typestore=typestore, offered_qos_profiles=c.ext.offered_qos_profiles
                    )
                writer.write(written[cid], stamp, raw)
        writer.close()
        paths.append(path)
    return paths


def stage_columns(result) -> str:
    return " | ".join(f"{t.wall_s:.1f}" for t in result.timings.values())


def markdown(bag: Path, method: str, bags: list[Path], runs: list[tuple[str, object, tuple]], model: str) -> str:
    serial = runs[0][1]
    first = serial.timings
    lines = [
        f"`run_batch` on {len(bags)} sessions cut from `{bag}` (`split_bag`, consecutive scans), verified with "
        f"{method}; sessions = each bag replayed as `replay_bag --fast` (odometry = ground truth with the "
        f"default 2 % / 0.02 deg/m drift) with its own loops, retrieval = Scan Context over the earlier bags "
        f"(every 5th keyframe, top 3), encode and verify = the cross-bag candidates, pose_graph = one graph over all "
        f"bags (a session each).",
        "",
        f"{sum(s['keyframes'] for s in serial.sessions)} keyframes in {len(bags)} bags; "
        f"{first['verify'].tasks} cross-bag candidates, {first['encode'].tasks} keyframes encoded for them; "
        f"{len(serial.loops)} loops, {sum(loop.accepted for loop in serial.loops)} accepted "
        f"({sum(loop.accepted and loop.source_bag != loop.target_bag for loop in serial.loops)} between bags). "
        f"Every Ray run gave the serial run's loops, in the same order: "
        f"{'yes' if all(r.loop_table() == serial.loop_table() for _, r, _ in runs) else 'NO'}.",
        "",
        "| run | load avg (1/5/15 min) | wall s | bags/hour | " + " | ".join(f"{name} s" for name in first) + " |",
        "|---|---|---|---|" + "---|" * len(first),
    ]
    for name, result, load in runs:
        lines.append(
            f"| {name} | {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} | {result.wall_s:.1f} | "
            f"{3600 * len(bags) / result.wall_s:.0f} | {stage_columns(result)} |"
        )
    by_workers = {result.workers: result for name, result, _ in runs if result.ray}
    if {1, 2} <= set(by_workers):
        load = next(load for _, result, load in runs if result is by_workers[2])[0]
        lines += [
            "",
            f"Speed-up with 2 workers: {by_workers[1].wall_s / by_workers[2].wall_s:.2f}x the 1-worker "
            f"Ray run. The serial run is the same tasks in this process, torch on one thread.",
        ]
        if load >= os.cpu_count():
            lines[-1] += (
                f" The load average before the 2-worker run was {load:.1f} on {os.cpu_count()} cores: "
                f"other jobs held the cores, so a second worker found no idle one and only split the "
                f"share of CPU the first had, while paying for a second process (its start and its own "
                f"copy of the weights, in sessions). The model below is what idle cores give."
            )
    lines += [
        "",
        "Work per stage (the tasks' own seconds, serial run): "
        + ", ".join(f"{name} {t.task_s:.1f} s in {t.tasks} tasks" for name, t in first.items() if t.tasks)
        + ".",
        "",
        model,
    ]
    return "\n".join(lines)


def predicted_wall(base, workers: int, overhead_s: float) -> float:
    """Wall time with `workers` from the parts of a 1-worker run: bags handed to the first free worker in order
    (as Ray does), encode and verify work shared out evenly, retrieval and the pose graph as they were."""
    free = [0.0] * workers
    for seconds in (s["seconds"] for s in base.sessions):
        heapq.heapreplace(free, free[0] + seconds)
    t = base.timings
    return (
        max(free)
        + t["retrieval"].wall_s
        + (t["encode"].task_s + t["verify"].task_s) / workers
        + t["pose_graph"].wall_s
        + overhead_s
    )


def scaling_model(ray_runs: dict[int, object]) -> str:
    base = ray_runs[1]
    t, bags = base.timings, [s["seconds"] for s in base.sessions]
    overhead = base.wall_s - sum(timing.wall_s for timing in t.values())
    lines = [
        "Model for N workers, from the parts of the Ray 1-worker run (N beyond the number of bags speeds up encode "
        "and verify only):",
        "",
        "    T(N) = sessions(N) + retrieval + (encode + verify) / N + pose_graph + ray",
        "",
        f"- sessions(N) [parallel by bag]: each bag replayed whole by one worker, bags handed out in order; here "
        f"{', '.join(f'{s:.1f}' for s in bags)} s per bag, {sum(bags):.1f} s on one worker, never less than the "
        f"longest bag ({max(bags):.1f} s). Within a bag the replay is serial: its own loops depend on its pose "
        f"graph as it goes.",
        f"- retrieval {t['retrieval'].wall_s:.2f} s and pose_graph {t['pose_graph'].wall_s:.2f} s [serial, in the "
        f"driver]: one Scan Context index over all keyframes; one GNC optimisation over all sessions.",
        f"- encode {t['encode'].task_s:.1f} s ({t['encode'].tasks} keyframes) and verify {t['verify'].task_s:.1f} s "
        f"({t['verify'].tasks} pairs) [parallel by task].",
        f"- ray {overhead:.1f} s [serial]: starting and stopping the local Ray and the object transfers (run wall "
        f"minus its stages); each worker process loads the PREDATOR weights once, inside its first bag.",
        "",
        "| N | predicted s | measured s |",
        "|---|---|---|",
    ]
    for workers in sorted({1, 2, 4, 8, *ray_runs}):
        measured = f"{ray_runs[workers].wall_s:.1f}" if workers in ray_runs else "-"
        lines.append(f"| {workers} | {predicted_wall(base, workers, overhead):.1f} | {measured} |")
    return "\n".join(lines)


def command(
    bag: Annotated[Path, typer.Option(help="the drive to cut into sessions")] = Path("bags/sample_drive"),
    parts: Annotated[int, typer.Option(help="sessions cut from it")] = 4,
    workers: Annotated[list[int], typer.Option(help="Ray worker counts (the model needs 1)")] = (1, 2),
    method: Annotated[str, typer.Option(help="loop verification")] = "predator",
    out: Annotated[Path, typer.Option(help="outputs of every run")] = Path("runs/benchmark_batch"),
    write: Annotated[
        Path | None, typer.Option(help=f"replace the '## {SECTION}' section of this Markdown file")
    ] = None,
) -> int:
    report = Report("benchmark batch", given_argv(), prefix="nice -n 10 ")
    out.mkdir(parents=True, exist_ok=True)
    bags = split_bag(bag, out, parts)
    settings = BatchSettings(method=method)
    load = os.getloadavg()
    runs = [("serial (no Ray)", run_batch(bags, out / "serial", 1, settings=settings, use_ray=False), load)]
    ray_runs = {}
    for count in workers:
        load = os.getloadavg()
        ray_runs[count] = run_batch(bags, out / f"ray_{count}", count, settings=settings)
        runs.append((f"Ray, {count} worker{'s' * (count > 1)}", ray_runs[count], load))
    intro, body = markdown(bag, method, bags, runs, scaling_model(ray_runs)).split("\n\n", 1)
    text = report.section(body, intro)
    print(text)
    identical = all(r.loop_table() == runs[0][1].loop_table() for _, r, _ in runs)
    if write:
        result = {
            "bags": len(bags),
            "identical": identical,
            "runs": [
                {"run": name, "ray": run.ray, "workers": run.workers, "wall_s": run.wall_s, "load": load[0]}
                for name, run, load in runs
            ],
        }
        report.write(write, f"## {SECTION}", text, "batch", result)
    return 0 if identical else 1


main = tool(command, lists=("--workers",))

if __name__ == "__main__":
    sys.exit(main())


def readme_rows(data: dict) -> list[tuple[str, str, str]]:
    ray = {run["workers"]: run for run in data["runs"] if run["ray"]}
    text = f"loops identical to the serial run: {'yes' if data['identical'] else 'NO'}"
    if {1, 2} <= set(ray):
        text += (
            f"; 2 workers {ray[1]['wall_s'] / ray[2]['wall_s']:.2f}x the 1-worker run "
            f"(load {ray[2]['load']:.1f} on 2 cores)"
        )
    return [(f"batch on Ray, {data['bags']} bags", text, link("Batch on Ray"))]
