"""Fine-tune PREDATOR on your own drives, without ground truth: pseudo ground truth from odometry + ICP,
held-out stretches, before/after recall by distance; writes the weights only when they got better
(docs/TRAINING.md, "Adapt to your sensor"). The work is in adapt/fine_tune.py, imported when the command runs.

Exit status: 0 weights written, 1 finished but no weights written (not better, or the drive is too short to
judge: the card says which), 2 bad options or weights, 3 unusable bag (no motion, no odometry, too short).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.replay.command import (
    DriftOption,
    FieldsOption,
    GroundTruthTopicOption,
    KissIcpOption,
    OdometryTopicOption,
    TopicOption,
)
from predator_ros.tool import tool

EXIT_NOT_WRITTEN, EXIT_USAGE, EXIT_BAD_BAG = 1, 2, 3
# What the regression on the shipped sensors was measured with (docs/BENCHMARKS.md, "Adapt to an unseen sensor")
DEFAULT_STEPS = 200


def command(
    bags: Annotated[list[Path], typer.Argument(help="rosbag2 directories, .mcap / .db3 files or ROS 1 .bag")],
    out: Annotated[Path, typer.Option("--out", help="adapted weights (.pt); the card goes beside it")],
    weights: Annotated[
        str | None, typer.Option(help="starting PREDATOR checkpoint (default: the shipped predator_ros/weights file)")
    ] = None,
    minutes: Annotated[float, typer.Option(min=0.0, help="fine-tuning time on the CPU at most (min)")] = 30.0,
    steps: Annotated[
        int,
        typer.Option(
            min=0, help="fine-tuning steps at most: the measured default; more move further from the start weights"
        ),
    ] = DEFAULT_STEPS,
    config: Annotated[
        Path | None, typer.Option(help="AdaptConfig YAML (predator_ros/adapt/config.py): thresholds, fine-tuning")
    ] = None,
    topic: TopicOption = None,
    fields: FieldsOption = "x,y,z",
    odometry_topic: OdometryTopicOption = None,
    ground_truth_topic: GroundTruthTopicOption = None,
    kiss_icp: KissIcpOption = False,
    drift: DriftOption = "0.02,0.02",
    no_progress: Annotated[bool, typer.Option("--no-progress", help="no progress bars")] = False,
) -> None:
    from predator_ros.adapt.config import AdaptConfig
    from predator_ros.adapt.fine_tune import run_adapt
    from predator_ros.adapt.pseudo_labels import AdaptError, OdometryOptions
    from predator_ros.config import ConfigError

    def fail(message: str, code: int) -> None:
        print(f"predator-ros adapt: error: {' '.join(message.split())}", file=sys.stderr)
        raise typer.Exit(code)

    names = tuple(fields.split(","))
    try:
        drift_values = tuple(float(v) for v in drift.split(","))
    except ValueError:
        drift_values = ()
    if len(names) != 3 or len(drift_values) != 2:
        fail(f"--fields needs x,y,z names and --drift SCALE,YAW_DEG_PER_M; got {fields!r}, {drift!r}", EXIT_USAGE)
    try:
        settings = AdaptConfig.from_yaml(config) if config else AdaptConfig()
    except (ConfigError, OSError) as error:
        fail(str(error), EXIT_USAGE)
    options = OdometryOptions(topic, names, odometry_topic, ground_truth_topic, kiss_icp, drift_values)
    try:
        result = run_adapt(bags, out, weights, minutes, steps, options, settings, progress=not no_progress)
    except AdaptError as error:
        fail(str(error), EXIT_USAGE if str(error).startswith("--weights") else EXIT_BAD_BAG)
    print(f"{result.verdict}; weights {'written to ' + str(out) if result.written else 'NOT written'}")
    raise typer.Exit(0 if result.written else EXIT_NOT_WRITTEN)


main = tool(command)
