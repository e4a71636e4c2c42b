"""Real time on this machine, as docs/REPLAY.md tells a user to run it: a bag played at its own rate
(`predator-ros replay BAG --realtime`) into a `registrar` process with its own KISS-ICP (or, with --drift,
an odometry topic). Per run: the clouds that reached the node, were shed and were processed, the odometry's
breaks, the loops against the bag's ground truth, the revisit events closed, the ATE, and the CPU seconds
of the node, its children (KISS-ICP, verification) and the player while the bag played. The same bag replayed offline
(`--fast`, the same odometry) gives the loops and ATE to compare with.

Example (the command behind docs/BENCHMARKS.md, "Real time at the defaults"):
    predator-ros benchmark realtime runs/bags/rt64b runs/bags/rt64d --runs 2 --write-markdown docs/BENCHMARKS.md

Each process competes for the cores with whatever else runs: the load average is recorded; pause other
jobs for a measurement that stands for the machine.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import uuid
from pathlib import Path
from typing import Annotated

import typer

from predator_ros.benchmarks.node import STATS_PERIOD_S, start_registrar, wait_until_up
from predator_ros.benchmarks.results import Report, link
from predator_ros.tool import given_argv, tool

HEADING = "### Real time at the defaults"
PARENT = "## Node"


def replay_command(bag: Path, out: Path, drift: str | None) -> list[str]:
    """`predator-ros replay` of the bag with the odometry of the benchmark; the mode is the caller's to add."""
    odometry = ["--drift", drift] if drift else ["--kiss-icp"]
    return [sys.executable, "-m", "predator_ros.cli", "replay", str(bag), *odometry, "--out", str(out), "--no-plots"]


def summary_row(summary: dict) -> dict:
    """What a run's summary.json says about loops, revisits and the ATE."""
    method = next(iter(summary["methods"].values()))
    counts, ate = summary["counts"], summary["evaluation"]["ate"]
    odometry = summary["timings"]["pipeline"].get("odometry", {})
    return {
        "processed": counts["scans"],
        "breaks": sum(counts.get("odometry_breaks", {}).values()),
        "verified": method["verified"],
        "accepted": method["accepted"],
        "correct": method["correct"],
        "false": method["false_positives"],
        "revisits": f"{method['revisit_events_found']}/{method['revisit_events']}",
        "ate_m": ate["corrected_rmse_m"],
        "odometry_ate_m": ate["odometry_rmse_m"],
        "odometry_median_ms": 1000 * odometry["median_s"] if odometry.get("median_s") else None,
        "odometry_p95_ms": 1000 * odometry["p95_s"] if odometry.get("p95_s") else None,
    }


def run_realtime(bag: Path, out: Path, drift: str | None, params: list[str]) -> dict:
    """One node, one --realtime replay into it; the row of the run."""
    namespace = f"/rt_{uuid.uuid4().hex[:8]}"
    # Frequent ~/stats: the replay measures the node's CPU during the bag between two of them.
    parameters = ["use_sim_time:=true", "reliability:=reliable", f"report_period_s:={STATS_PERIOD_S}", *params]
    if drift:
        parameters.append("odometry_topic:=odom")
    log = tempfile.NamedTemporaryFile("w+", prefix="registrar_", suffix=".log")
    node = start_registrar(namespace, parameters, log)
    try:
        wait_until_up(lambda: "listening on" in Path(log.name).read_text(), node, log)  # its start-up line
        topics = ["--points-topic", f"{namespace}/points", "--odom-topic", f"{namespace}/odom"]
        subprocess.run(
            [
                *replay_command(bag, out, drift),
                "--realtime",
                "--no-progress",
                *topics,
                "--node-name",
                f"{namespace}/registrar",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    finally:
        node.send_signal(signal.SIGINT)  # as Ctrl-C: the node stops its threads and children
        try:
            node.wait(timeout=30)
        except subprocess.TimeoutExpired:
            node.kill()
    summary = json.loads((out / "summary.json").read_text())
    realtime = summary["realtime"]
    return {
        **summary_row(summary),
        "sent": realtime["clouds_sent"],
        "reached": realtime["clouds_reached_node"],
        "shed": realtime["clouds_shed"],
        "processed": realtime["clouds_processed"],
        "cpu_during_bag": realtime["cpu_during_bag"],  # node, its children, player (replay/realtime.py)
        "bag_s": realtime["bag_s"],
    }


def fast_options(params: list[str]) -> list[str]:
    """The node parameters ("name:=value") as `replay --fast` options: mapping settings by --set, the verification
    method by --method; the node's own (threads, topics, niceness) have no offline counterpart."""
    from predator_ros.mapping.config import parameter_specs

    mapping = {spec.name for spec in parameter_specs()}
    options = []
    for parameter in params:
        name, _, value = parameter.partition(":=")
        if name in mapping:
            options += ["--set", f"{name}={value}"]
        elif name == "verification.method":
            options += ["--method", value]
    return options


def run_fast(bag: Path, out: Path, drift: str | None, params: list[str]) -> dict:
    settings = fast_options(params)
    subprocess.run(
        [*replay_command(bag, out, drift), "--fast", "--no-progress", *settings], check=True, stdout=subprocess.DEVNULL
    )
    return summary_row(json.loads((out / "summary.json").read_text()))


def section(drive: dict, odometry: str) -> str:
    """The table of one bag's runs (`drive`: a result's entry)."""
    fast = drive["fast"]
    lines = [
        f"Bag `{drive['bag']}` ({drive['description'] or 'no description'}), {odometry}; the first row replayed "
        "offline (`--fast`), the others at rate 1 into a node.",
        "",
        "| run | processed / sent (shed) | odometry median / p95 ms | breaks | verified: correct, false | revisits | "
        "ATE after loops | CPU s while the bag played: node, its children, player (bag s) |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def ms(row):
        if row["odometry_median_ms"] is None:
            return "-"
        return f"{row['odometry_median_ms']:.0f} / {row['odometry_p95_ms']:.0f}"

    def cpu(row):
        used = row["cpu_during_bag"]
        return "-" if used is None else f"{used['node_s']:.0f}, {used['children_s']:.0f}, {used['player_s']:.0f}"

    def ate(row):
        start = f"{row['odometry_ate_m']:.2f} -> " if row["odometry_ate_m"] is not None else ""
        return f"{start}{row['ate_m']:.2f} m"

    lines.append(
        f"| `--fast` | {fast['processed']} | {ms(fast)} | {fast['breaks']} | {fast['verified']}: {fast['correct']}, "
        f"{fast['false']} | {fast['revisits']} | {ate(fast)} | - |"
    )
    for number, row in enumerate(drive["runs"], 1):
        lines.append(
            f"| realtime {number} | {row['processed']} / {row['sent']} ({row['shed']}) | {ms(row)} | {row['breaks']} | "
            f"{row['verified']}: {row['correct']}, {row['false']} | {row['revisits']} | {ate(row)} | "
            f"{cpu(row)} ({row['bag_s']:.0f}) |"
        )
    return "\n".join(lines) + "\n"


def readme_rows(result: dict) -> list[tuple[str, str, str]]:
    rows = []
    for drive in result["drives"]:
        runs = drive["runs"]
        processed = ", ".join(f"{row['processed']}/{row['sent']}" for row in runs)
        ates = ", ".join(f"{row['ate_m']:.2f}" for row in runs)
        false = sum(row["false"] for row in [drive["fast"], *runs])
        rows.append(
            (
                f"real time, {result['odometry']}, 2 cores: {drive['description']}",
                f"clouds processed {processed}; revisits {', '.join(row['revisits'] for row in runs)}; ATE {ates} m "
                f"(`--fast` {drive['fast']['ate_m']:.2f} m); {false} false loops",
                link("Node"),
            )
        )
    return rows


def command(
    bags: Annotated[list[Path], typer.Argument(help="bags with ground truth, e.g. made by predator-ros kitti-to-bag")],
    runs: Annotated[int, typer.Option(min=1, help="real-time runs per bag (each a fresh node)")] = 2,
    drift: Annotated[
        str | None,
        typer.Option(help="SCALE,YAW_DEG_PER_M: an odometry topic from the ground truth (default: KISS-ICP)"),
    ] = None,
    param: Annotated[list[str], typer.Option(help="a node parameter, name:=value (repeatable)")] = (),
    description: Annotated[list[str], typer.Option(help="what each bag is, in their order (for the README)")] = (),
    out: Annotated[Path, typer.Option(help="the replays' outputs go under this folder")] = Path("runs/bench_realtime"),
    write_markdown: Annotated[Path | None, typer.Option()] = None,
) -> int:
    report = Report("benchmark realtime", given_argv())
    params, descriptions = list(param), list(description)
    if len(descriptions) > len(bags):
        raise typer.BadParameter(f"{len(descriptions)} descriptions for {len(bags)} bags", param_hint="--description")
    drives = []
    for number, bag in enumerate(bags):
        folder = out / bag.name
        drives.append(
            {
                "bag": str(bag),
                "description": descriptions[number] if number < len(descriptions) else "",
                "fast": run_fast(bag, folder / "fast", drift, params),
                "runs": [run_realtime(bag, folder / f"realtime_{n}", drift, params) for n in range(1, runs + 1)],
            }
        )
    odometry = f"odometry topic (drift {drift})" if drift else "the node's own KISS-ICP"
    result = {"odometry": odometry, "drives": drives}
    body = "\n".join(section(drive, odometry) for drive in drives)
    text = report.section(body, intro=(__doc__ or "").split("\n\n", 2)[0])
    if write_markdown:
        report.write(write_markdown, HEADING, text, "realtime", result, PARENT)
    print(text)
    return 0


main = tool(command, lists=("--param", "--description"))

if __name__ == "__main__":
    sys.exit(main())
