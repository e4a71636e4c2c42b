"""`replay_bag BAG [--out DIR]`: replay a bag through the loop-closure pipeline, evaluate, plot.

  --fast      (default) drive the mapping core directly, deterministic, as fast as it computes
  --realtime  publish the bag into a running `registrar` node over DDS with /clock, at --rate
Outputs in --out: replay.mcap/ (every output topic of the node), summary.json, trajectory.png,
overlap_pair.png; a table on stdout (precision/recall/ATE when the bag has ground truth).

Multi-session (--fast): --save-map DIR writes the session's map (the node's load_directory reads it);
--prior-map DIR loads a saved map as session 0 and merges the bag into it as a new session in its own
odometry frame (see replay/multi_session.py for its outputs).

Odometry, in this order: --kiss-icp; else an odometry topic (--odometry-topic or the one
non-ground-truth nav_msgs/Odometry topic); else, when the bag has ground truth (e.g.
/kitti/ground_truth), that ground truth with a simulated drift (--drift SCALE,YAW_DEG_PER_M,
default 0.02,0.02; 0,0 = the ground truth itself); else KISS-ICP on the clouds.

Exit status: 0 done, 2 bad options or configuration, 3 unusable or faulty bag (what was replayed
before a fault is still written out), 130 interrupted (likewise).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml

from predator_ros.bags.reader import ReplayError, UsageError
from predator_ros.evaluation import Drift
from predator_ros.mapping import ConfigError, MappingConfig, with_updates

EXIT_USAGE, EXIT_BAD_BAG, EXIT_INTERRUPTED = 2, 3, 130


def parse_args(argv=None) -> argparse.Namespace:
    from predator_ros.mapping.verifiers import METHODS

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", type=Path, help="rosbag2 directory, .mcap / .db3 file, or ROS 1 .bag")
    parser.add_argument("--out", type=Path, help="output directory (default: runs/replay_<bag name>)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--fast", action="store_true", help="drive the mapping core directly (default)")
    mode.add_argument("--realtime", action="store_true", help="publish into a running registrar over DDS")
    parser.add_argument("--method", choices=METHODS, default="predator", help="loop verification (default predator)")
    parser.add_argument(
        "--compare",
        nargs="*",
        choices=METHODS,
        metavar="METHOD",
        help="also verify every candidate with these methods (default: icp fpfh_ransac, without --method's own)",
    )
    parser.add_argument("--weights", help="PREDATOR checkpoint (default: the shipped predator_ros/weights file)")
    parser.add_argument("--device", default="cpu", help="torch device for PREDATOR (default cpu)")
    parser.add_argument(
        "--config",
        type=Path,
        help="mapping config YAML: MappingConfig sections, or the node's parameter file (config/registrar.yaml)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a mapping parameter, e.g. --set loop.search_radius=30 (repeatable)",
    )
    parser.add_argument("--topic", help="PointCloud2 topic (default: auto)")
    parser.add_argument("--fields", default="x,y,z", help="names of the x, y, z fields (default x,y,z)")
    parser.add_argument("--odometry-topic", help="nav_msgs/Odometry topic (default: auto)")
    parser.add_argument("--ground-truth-topic", help="nav_msgs/Odometry ground truth (default: auto; '' for none)")
    parser.add_argument("--kiss-icp", action="store_true", help="odometry from the clouds with KISS-ICP")
    parser.add_argument(
        "--drift",
        default="0.02,0.02",
        help="simulated odometry drift from ground truth: SCALE,YAW_DEG_PER_M (default 0.02,0.02)",
    )
    parser.add_argument(
        "--save-map",
        type=Path,
        metavar="DIR",
        help="write the map (with --prior-map: the merged map) to DIR, as the node's load_directory reads",
    )
    parser.add_argument(
        "--prior-map",
        type=Path,
        metavar="DIR",
        help="load the map saved in DIR as session 0; this bag becomes a new session merged into it",
    )
    parser.add_argument("--rate", type=float, default=1.0, help="--realtime: playback speed (default 1.0)")
    parser.add_argument("--node-name", default="/registrar", help="--realtime: the node's name (default /registrar)")
    parser.add_argument("--points-topic", default="/points", help="--realtime: topic the node listens on for clouds")
    parser.add_argument("--odom-topic", default="/odom", help="--realtime: topic to publish odometry on")
    parser.add_argument(
        "--drain-timeout",
        type=float,
        default=60.0,
        help="--realtime: seconds to wait for the node to finish verifying after the bag",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    args.fields = tuple(args.fields.split(","))
    if len(args.fields) != 3:
        parser.error(f"--fields needs three names x,y,z; got {','.join(args.fields)}")
    try:
        args.drift = Drift(*(float(v) for v in args.drift.split(",")))
    except (TypeError, ValueError):
        parser.error(f"--drift needs SCALE,YAW_DEG_PER_M, e.g. 0.02,0.02; got {args.drift}")
    if args.rate <= 0:
        parser.error("--rate must be positive")
    if args.realtime and (args.save_map or args.prior_map):
        parser.error("--save-map and --prior-map need --fast (a node: -p prior_map:=DIR, ~/save_keyframes)")
    if args.compare is not None:
        args.compare = [m for m in (args.compare or ["icp", "fpfh_ransac"]) if m != args.method]
    args.out = args.out or Path("runs") / f"replay_{args.bag.resolve().name.removesuffix('.mcap')}"
    return args


def load_mapping_config(path: Path | None, overrides: list[str]) -> MappingConfig:
    """MappingConfig from YAML (sections, or a node parameter file's dotted names) plus KEY=VALUE overrides."""
    config = MappingConfig()
    if path is not None:
        data = yaml.safe_load(path.read_text()) or {}
        nodes = [v["ros__parameters"] for v in data.values() if isinstance(v, dict) and "ros__parameters" in v]
        if nodes:  # the node's file: take the mapping parameters (dotted, outside verification.*)
            config = with_updates(
                config, {k: v for k, v in nodes[0].items() if "." in k and not k.startswith("verification.")}
            )
        else:
            config = MappingConfig.from_dict(data)
    updates = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--set needs KEY=VALUE, got {item!r}")
        updates[key.strip()] = yaml.safe_load(value)
    return with_updates(config, updates) if updates else config


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        config = load_mapping_config(args.config, args.set)
    except (ConfigError, OSError, yaml.YAMLError) as error:
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]  # one line, as every error
        print(f"replay_bag: error: {lines[0]} {'; '.join(lines[1:])}".rstrip(), file=sys.stderr)
        return EXIT_USAGE
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if args.realtime:
        from predator_ros.replay.realtime import run_realtime as run
    else:
        from predator_ros.replay.session import run_fast as run
    try:
        result = run(args, config)
    except ReplayError as error:  # nothing could be replayed: the bag (or an option) is unusable
        from predator_ros.replay.session import write_failure

        write_failure(args, str(error))
        print(f"replay_bag: error: {error}", file=sys.stderr)
        return EXIT_BAD_BAG if not isinstance(error, UsageError) else EXIT_USAGE
    print(result.table)
    unused = result.summary.get("input", {}).get("unused_time_field")
    if unused:
        print(
            f"note: the clouds carry per-point times (field '{unused}'), used as they are: if the driver does not "
            "deskew them, replay with --set scan.time_field=auto"
        )
    print(f"replayed {result.scans} scans in {time.perf_counter() - start:.1f} s; outputs in {args.out}")
    if result.fault:
        print(f"replay_bag: error: {result.fault}", file=sys.stderr)
        return EXIT_INTERRUPTED if result.interrupted else EXIT_BAD_BAG
    return 0


if __name__ == "__main__":
    sys.exit(main())
