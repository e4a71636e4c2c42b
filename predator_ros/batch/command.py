"""`predator-ros batch BAG... --out DIR --workers N`: many bags at once on Ray, merged into one map.

A local Ray with N CPUs is started for the run (nothing to set up), or the tasks go to the running
cluster named by RAY_ADDRESS (its workers need predator_ros installed). --serial runs every task in
this process instead, without Ray: the reference the Ray run equals. Outputs in --out: summary.json
(loops, sessions, timings per stage) and trajectories.npz (each bag's keyframe poses in bag 0's frame).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.evaluation import Drift
from predator_ros.tool import chosen, tool


def command(
    bags: Annotated[list[Path], typer.Argument(help="rosbag2 directories or files, one drive each")],
    out: Annotated[Path, typer.Option(help="output directory")] = Path("runs/batch"),
    workers: Annotated[int, typer.Option(help="CPUs of the local Ray")] = 2,
    serial: Annotated[bool, typer.Option("--serial", help="run every task here, without Ray")] = False,
    method: Annotated[str, typer.Option(help="loop verification")] = "predator",
    weights: Annotated[str | None, typer.Option(help="PREDATOR checkpoint (default: the shipped one)")] = None,
    device: Annotated[str, typer.Option(help="torch device for PREDATOR")] = "cpu",
    config: Annotated[Path | None, typer.Option(help="mapping config YAML, as replay_bag --config")] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", metavar="KEY=VALUE", help="override a mapping parameter, as replay_bag --set (repeatable)"
        ),
    ] = None,
    drift: Annotated[
        str, typer.Option(help="simulated odometry drift of bags with ground truth only: SCALE,YAW_DEG_PER_M")
    ] = "0.02,0.02",
    query_every: Annotated[
        int, typer.Option(help="a later bag's keyframes query the earlier bags every this many")
    ] = 5,
) -> int:
    from predator_ros.batch.run import run_batch
    from predator_ros.batch.settings import BatchSettings
    from predator_ros.mapping import ConfigError
    from predator_ros.mapping.verifiers import METHODS
    from predator_ros.replay.command import load_mapping_config

    chosen([method], METHODS, "--method")
    if workers < 1 or query_every < 1:
        raise typer.BadParameter("--workers and --query-every must be at least 1")
    try:
        odometry_drift = Drift(*(float(v) for v in drift.split(",")))
    except (TypeError, ValueError):
        raise typer.BadParameter(f"--drift needs SCALE,YAW_DEG_PER_M, e.g. 0.02,0.02; got {drift}") from None
    try:
        mapping = load_mapping_config(config, set_ or [])
    except (ConfigError, OSError) as error:
        print(f"predator-ros batch: error: {error}", file=sys.stderr)
        return 2
    settings = BatchSettings(method, mapping, odometry_drift, weights, device, query_every)
    result = run_batch(bags, out, 1 if serial else workers, settings=settings, use_ray=not serial)
    table = result.loop_table()
    print(
        f"{len(bags)} bags in {result.wall_s:.1f} s ({'serial' if serial else f'{workers} workers'}):"
        f" {sum(a for *_, a in table)} of {len(table)} loops accepted, "
        f"{sum(a and s != t for s, _, t, _, a in table)} between bags; outputs in {out}"
    )
    for name, timing in result.timings.items():
        print(f"  {name:<10} {timing.wall_s:7.1f} s wall, {timing.task_s:7.1f} s in {timing.tasks} tasks")
    return 0 if not any(s["fault"] for s in result.sessions) else 3


main = tool(command)

if __name__ == "__main__":
    sys.exit(main())
