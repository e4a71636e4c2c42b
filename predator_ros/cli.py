"""`predator-ros`: one command for every tool that runs without `ros2 launch`.

    predator-ros replay bags/sample_drive --method fpfh_ransac --compare --out runs/sample
    predator-ros benchmark registration --help
    predator-ros plot pair-overlaps --help

Each tool keeps its options in one place: the typer command of its library module, whose
`main(argv)` (predator_ros/tool.py) `replay_bag`, launchless_scripts/ and the tests call too. A
subcommand here hands its arguments, --help included, to that `main` unparsed; the module is imported
only when its subcommand runs, so `predator-ros --help` is instant and ROS-free.

To add a subcommand: a (group, name, module, summary) row in TOOLS (the module has
`main = tool(command)`).
"""

from __future__ import annotations

import importlib
import sys

import typer

app = typer.Typer(
    name="predator-ros",
    no_args_is_help=True,
    add_completion=False,
    help="PREDATOR loop closure for LiDAR: replay, data, training, benchmarks.",
)
benchmark = typer.Typer(no_args_is_help=True, help="Measure registration, the model, the node, the replay ...")
plot = typer.Typer(no_args_is_help=True, help="Pictures for the docs.")
app.add_typer(benchmark, name="benchmark")
app.add_typer(plot, name="plot")

# (group, name, module with main(argv), one-line summary)
TOOLS = [
    (app, "replay", "predator_ros.replay.command", "Replay a bag through the loop-closure pipeline (= replay_bag)."),
    (app, "kitti-to-bag", "predator_ros.bags.kitti_to_bag", "Convert a KITTI-format sequence to a rosbag2."),
    (app, "make-sample-bag", "predator_ros.bags.make_sample_bag", "Make the sample bag of bags/."),
    (
        app,
        "make-second-session",
        "predator_ros.bags.make_second_session",
        "Make bags/sample_drive_reverse: the sample area driven the other way round.",
    ),
    (
        app,
        "make-synthetic-kitti",
        "predator_ros.data.synthetic.make_synthetic_kitti",
        "Generate one synthetic KITTI-format sequence.",
    ),
    (
        app,
        "make-data",
        "predator_ros.training.make_training_data",
        "Generate and prepare the training/val/test data of a data spec.",
    ),
    (app, "make-kernel-points", "predator_ros.model.make_kernel_points", "Recreate the rigid KPConv kernel."),
    (app, "train", "predator_ros.training.train", "Train PREDATOR on the prepared data."),
    (app, "adapt", "predator_ros.adapt.command", "Fine-tune PREDATOR on your own bags, no ground truth."),
    (app, "batch", "predator_ros.batch.command", "Many bags at once on Ray, merged into one map."),
    (
        app,
        "calibrate-acceptance",
        "predator_ros.benchmarks.acceptance_calibration",
        "Calibrate the loop-acceptance thresholds on held-out pairs.",
    ),
    (app, "docs", "predator_ros.docs", "Regenerate the README results table, the parameter docs and params file."),
    (
        app,
        "params-table",
        "predator_ros.parameter_table",
        "Print the registrar's parameters (README table, or --yaml the params file).",
    ),
    (
        benchmark,
        "registration",
        "predator_ros.benchmarks.registration",
        "PREDATOR vs FPFH, ICP, GICP on held-out pairs; back-end sweep.",
    ),
    (benchmark, "model", "predator_ros.benchmarks.model", "Time and size the PREDATOR network."),
    (benchmark, "node", "predator_ros.benchmarks.node", "A generated drive in real time into a registrar."),
    (benchmark, "replay", "predator_ros.benchmarks.replay", "Replay bags --fast: the Replay and Drift sweep sections."),
    (
        benchmark,
        "place-recognition",
        "predator_ros.benchmarks.place_recognition",
        "Recall of the place-recognition candidates.",
    ),
    (
        benchmark,
        "relocalization",
        "predator_ros.benchmarks.relocalization",
        "Find held-out scans in a 1000-keyframe map; scans elsewhere not found.",
    ),
    (benchmark, "memory", "predator_ros.benchmarks.memory", "RSS over a long keyframe stream."),
    (benchmark, "batch", "predator_ros.benchmarks.batch", "run_batch with 1 and 2 workers: throughput, scaling."),
    (
        benchmark,
        "multi-session",
        "predator_ros.benchmarks.multi_session",
        "Held-out drives split in two sessions, the second merged with no prior.",
    ),
    (benchmark, "synthetic", "predator_ros.benchmarks.synthetic", "Time the synthetic data generator."),
    (benchmark, "training", "predator_ros.benchmarks.training", "Seconds per training step, per variant."),
    (
        benchmark,
        "real-scans",
        "predator_ros.benchmarks.real_scans",
        "PREDATOR, FPFH+RANSAC and ICP on the real scans of ../shared/real.",
    ),
    (
        benchmark,
        "sensor-realism",
        "predator_ros.benchmarks.sensor_realism",
        "Statistics of real scans (../shared/real) against the generator's.",
    ),
    (
        benchmark,
        "odometry-edges",
        "predator_ros.benchmarks.odometry_edges",
        "Drift left by the ICP-measured odometry edges, and their time per keyframe.",
    ),
    (benchmark, "stress", "predator_ros.benchmarks.node_stress", "Flood a registrar and count every cloud."),
    (
        benchmark,
        "realtime",
        "predator_ros.benchmarks.realtime",
        "A bag at its own rate into a registrar: clouds kept, loops, ATE, CPU.",
    ),
    (plot, "pair-overlaps", "predator_ros.data.plot_pair_overlaps", "Histogram of mined pair overlaps."),
    (plot, "synthetic-world", "predator_ros.data.synthetic.plot_synthetic_world", "Pictures of synthetic worlds."),
]

# The tool parses its own arguments: typer passes everything on, --help too.
PASS_THROUGH = {"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []}


def _add_tool(group: typer.Typer, name: str, module: str, summary: str) -> None:
    def command(ctx: typer.Context) -> None:
        raise typer.Exit(importlib.import_module(module).main(list(ctx.args), prog_name=ctx.command_path) or 0)

    group.command(name, help=f"{summary} Options: --help.", context_settings=PASS_THROUGH, add_help_option=False)(
        command
    )


for _group, _name, _module, _summary in TOOLS:
    _add_tool(_group, _name, _module, _summary)


def main() -> None:
    """The `predator-ros` console script."""
    app()


def run(*command: str) -> None:
    """`predator-ros COMMAND... ARGS` with this process's arguments: what launchless_scripts/ call."""
    app([*command, *sys.argv[1:]], prog_name="predator-ros")


if __name__ == "__main__":
    main()
