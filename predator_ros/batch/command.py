"""`predator-ros batch BAG... --out DIR --workers N`: many bags at once on Ray, merged into one map.

A local Ray with N CPUs is started for the run (nothing to set up), or the tasks go to the running
cluster named by RAY_ADDRESS (its workers need predator_ros installed). --serial runs every task in
this process instead, without Ray: the reference the Ray run equals. Outputs in --out: summary.json
(loops, sessions, timings per stage) and trajectories.npz (each bag's keyframe poses in bag 0's frame).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from predator_ros.evaluation import Drift


def parse_args(argv=None) -> argparse.Namespace:
    from predator_ros.mapping.verifiers import METHODS

    parser = argparse.ArgumentParser(
        prog="predator-ros batch", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("bags", nargs="+", type=Path, help="rosbag2 directories or files, one drive each")
    parser.add_argument("--out", type=Path, default=Path("runs/batch"), help="output directory (default runs/batch)")
    parser.add_argument("--workers", type=int, default=2, help="CPUs of the local Ray (default 2)")
    parser.add_argument("--serial", action="store_true", help="run every task here, without Ray")
    parser.add_argument("--method", choices=METHODS, default="predator", help="loop verification (default predator)")
    parser.add_argument("--weights", help="PREDATOR checkpoint (default: the shipped one)")
    parser.add_argument("--device", default="cpu", help="torch device for PREDATOR (default cpu)")
    parser.add_argument("--config", type=Path, help="mapping config YAML, as replay_bag --config")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a mapping parameter, as replay_bag --set (repeatable)",
    )
    parser.add_argument(
        "--drift",
        default="0.02,0.02",
        help="simulated odometry drift of bags with ground truth only: SCALE,YAW_DEG_PER_M (default 0.02,0.02)",
    )
    parser.add_argument(
        "--query-every",
        type=int,
        default=5,
        help="a later bag's keyframes query the earlier bags every this many (default 5)",
    )
    args = parser.parse_args(argv)
    if args.workers < 1 or args.query_every < 1:
        parser.error("--workers and --query-every must be at least 1")
    try:
        args.drift = Drift(*(float(v) for v in args.drift.split(",")))
    except (TypeError, ValueError):
        parser.error(f"--drift needs SCALE,YAW_DEG_PER_M, e.g. 0.02,0.02; got {args.drift}")
    return args


def settings_from(args: argparse.Namespace):
    from predator_ros.batch.settings import BatchSettings
    from predator_ros.replay.command import load_mapping_config

    return BatchSettings(
        args.method, load_mapping_config(args.config, args.set), args.drift, args.weights, args.device, args.query_every
    )


def main(argv=None) -> int:
    from predator_ros.batch.run import run_batch
    from predator_ros.mapping import ConfigError

    args = parse_args(argv)
    try:
        settings = settings_from(args)
    except (ConfigError, OSError) as error:
        print(f"predator-ros batch: error: {error}", file=sys.stderr)
        return 2
    result = run_batch(
        args.bags, args.out, 1 if args.serial else args.workers, settings=settings, use_ray=not args.serial
    )
    table = result.loop_table()
    print(
        f"{len(args.bags)} bags in {result.wall_s:.1f} s ({'serial' if args.serial else f'{args.workers} workers'}):"
        f" {sum(a for *_, a in table)} of {len(table)} loops accepted, "
        f"{sum(a and s != t for s, _, t, _, a in table)} between bags; outputs in {args.out}"
    )
    for name, timing in result.timings.items():
        print(f"  {name:<10} {timing.wall_s:7.1f} s wall, {timing.task_s:7.1f} s in {timing.tasks} tasks")
    return 0 if not any(s["fault"] for s in result.sessions) else 3


if __name__ == "__main__":
    sys.exit(main())
