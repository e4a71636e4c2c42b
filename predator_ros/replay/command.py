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

import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated

import typer
import yaml

from predator_ros.bags.reader import ReplayError, UsageError
from predator_ros.evaluation import Drift
from predator_ros.mapping import ConfigError, MappingConfig, with_updates
from predator_ros.tool import chosen, parse, tool

EXIT_USAGE, EXIT_BAD_BAG, EXIT_INTERRUPTED = 2, 3, 130


# How a drive is read from a bag: the replay's options, shared with every command that reads drives as it does.
TopicOption = Annotated[str | None, typer.Option("--topic", help="PointCloud2 topic (default: auto)")]
FieldsOption = Annotated[str, typer.Option("--fields", help="names of the x, y, z fields")]
OdometryTopicOption = Annotated[
    str | None, typer.Option("--odometry-topic", help="nav_msgs/Odometry topic (default: auto)")
]
GroundTruthTopicOption = Annotated[
    str | None, typer.Option("--ground-truth-topic", help="nav_msgs/Odometry ground truth (default: auto; '' for none)")
]
KissIcpOption = Annotated[bool, typer.Option("--kiss-icp", help="odometry from the clouds with KISS-ICP")]
DriftOption = Annotated[
    str,
    typer.Option(
        "--drift", help="odometry simulated from ground truth (no odometry topic), drifting: SCALE,YAW_DEG_PER_M"
    ),
]


def command(
    bag: Annotated[Path, typer.Argument(help="rosbag2 directory, .mcap / .db3 file, or ROS 1 .bag")],
    out: Annotated[Path | None, typer.Option(help="output directory (default: runs/replay_<bag name>)")] = None,
    fast: Annotated[bool, typer.Option("--fast", help="drive the mapping core directly (default)")] = False,
    realtime: Annotated[bool, typer.Option("--realtime", help="publish into a running registrar over DDS")] = False,
    method: Annotated[str, typer.Option(help="loop verification")] = "predator",
    compare: Annotated[
        list[str] | None,
        typer.Option(
            metavar="METHOD",
            help="also verify every candidate with these methods (none given: icp fpfh_ransac, without --method's own)",
        ),
    ] = None,
    weights: Annotated[str | None, typer.Option(help="PREDATOR checkpoint (default: the shipped weights file)")] = None,
    device: Annotated[str, typer.Option(help="torch device for PREDATOR")] = "cpu",
    config: Annotated[
        Path | None,
        typer.Option(
            help="mapping config YAML: MappingConfig sections, or the node's parameter file (config/registrar.yaml)"
        ),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="KEY=VALUE",
            help="override a mapping parameter, e.g. --set loop.search_radius=30 (repeatable)",
        ),
    ] = None,
    topic: TopicOption = None,
    fields: FieldsOption = "x,y,z",
    odometry_topic: OdometryTopicOption = None,
    ground_truth_topic: GroundTruthTopicOption = None,
    kiss_icp: KissIcpOption = False,
    drift: DriftOption = "0.02,0.02",
    save_map: Annotated[
        Path | None,
        typer.Option(
            metavar="DIR",
            help="write the map (with --prior-map: the merged map) to DIR, as the node's load_directory reads",
        ),
    ] = None,
    prior_map: Annotated[
        Path | None,
        typer.Option(
            metavar="DIR", help="load the map saved in DIR as session 0; this bag becomes a new session merged into it"
        ),
    ] = None,
    rate: Annotated[float, typer.Option(help="--realtime: playback speed")] = 1.0,
    node_name: Annotated[str, typer.Option(help="--realtime: the node's name")] = "/registrar",
    points_topic: Annotated[str, typer.Option(help="--realtime: topic the node listens on for clouds")] = "/points",
    odom_topic: Annotated[str, typer.Option(help="--realtime: topic to publish odometry on")] = "/odom",
    drain_timeout: Annotated[
        float, typer.Option(help="--realtime: seconds to wait for the node to finish verifying after the bag")
    ] = 60.0,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip the PNGs")] = False,
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress bar")] = False,
) -> int:
    return replay(options(SimpleNamespace(**locals())))


def options(args: SimpleNamespace) -> SimpleNamespace:
    """The command's options checked and completed, as the replay (session.py, realtime.py) reads them."""
    from predator_ros.mapping.verifiers import METHODS

    args.set = args.set_ or []
    del args.set_
    if args.method not in METHODS:
        raise typer.BadParameter(f"{args.method}: choose from {', '.join(METHODS)}", param_hint="--method")
    if args.fast and args.realtime:
        raise typer.BadParameter("--fast and --realtime exclude each other", param_hint="--realtime")
    fields, args.fields = args.fields, tuple(args.fields.split(","))
    if len(args.fields) != 3:
        raise typer.BadParameter(f"--fields needs three names x,y,z; got {fields}", param_hint="--fields")
    try:
        args.drift = Drift(*(float(v) for v in args.drift.split(",")))
    except (TypeError, ValueError):
        raise typer.BadParameter(f"--drift needs SCALE,YAW_DEG_PER_M, e.g. 0.02,0.02; got {args.drift}") from None
    if args.rate <= 0:
        raise typer.BadParameter("--rate must be positive", param_hint="--rate")
    if args.realtime and (args.save_map or args.prior_map):
        raise typer.BadParameter("--save-map and --prior-map need --fast (a node: -p prior_map:=DIR, ~/save_keyframes)")
    if args.compare is not None:
        compared = chosen(args.compare, METHODS, "--compare") or ["icp", "fpfh_ransac"]
        args.compare = [m for m in compared if m != args.method]
    args.out = args.out or Path("runs") / f"replay_{args.bag.resolve().name.removesuffix('.mcap')}"
    return args


def parse_args(argv: list[str]) -> SimpleNamespace:
    """The options `replay_bag ARGV` runs with, without running it (what a batch task replays each bag with)."""
    return options(SimpleNamespace(**parse(main, argv)))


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


def replay(args: SimpleNamespace) -> int:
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
    breaks = result.summary.get("counts", {}).get("odometry_breaks")
    if breaks:
        print(
            f"warning: the odometry lost its track {sum(breaks.values())} times {breaks}: each break starts a new "
            "odometry segment, placed by its loops alone (see odometry.break_* in docs/NODE.md)"
        )
    print(f"replayed {result.scans} scans in {time.perf_counter() - start:.1f} s; outputs in {args.out}")
    if result.fault:
        print(f"replay_bag: error: {result.fault}", file=sys.stderr)
        return EXIT_INTERRUPTED if result.interrupted else EXIT_BAD_BAG
    return 0


main = tool(command, lists=("--compare",))

if __name__ == "__main__":
    sys.exit(main())
