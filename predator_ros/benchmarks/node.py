"""Replay a generated 10 Hz LiDAR drive in real time into a `registrar` process and report whether
it kept up: per-scan callback time, scan-to-/tf latency, per-candidate verification time and
candidate latency (queue wait + verification), median and p95, plus drops. The node is measured from
outside (its ROS client is predator_ros/ros/node_probe.py).

Example (the command behind the numbers in docs/BENCHMARKS.md, section Node):
    predator-ros benchmark node --scans 300 --method fpfh_ransac --write docs/BENCHMARKS.md

The drive (synthetic town with revisits, odometry from the ground truth with drift) is generated and
serialised before the clock starts; the node runs in its own process (python -m, from this checkout),
so only DDS and the node's own work are measured. The latency of a scan runs from publishing it to
receiving the map -> odom transform the node publishes at the end of its callback, stamped with the
scan's stamp (transform_tolerance 0). The node's own timings come from its ~/stats.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import typer

from predator_ros.benchmarks.results import Report, write_section
from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.messages.stamps import output_nanoseconds
from predator_ros.tool import given_argv, tool

ROOT = Path(__file__).resolve().parents[2]  # the checkout the node process imports from
PERIOD_S = 0.1  # 10 Hz
ODOMETRY_HOLD_S = 3.0
STATS_PERIOD_S = 0.5
START_STAMP = 1000.0


@dataclass
class NodeBenchmarkConfig:
    scans: int = 300
    beams: int = 32
    seed: int = 3
    revisits: int = 2  # revisit events the drive must have
    method: str = "fpfh_ransac"
    kiss_icp: bool = False  # no odometry topic: the node runs KISS-ICP
    params: list[str] = field(default_factory=list)  # more registrar parameters, "name:=value"
    drain_timeout: float = 120.0  # s to wait for the verification queue after the drive


@dataclass
class NodeBenchmarkRun:
    stats: dict  # the node's last ~/stats message
    latencies: np.ndarray  # s, scan published -> its /tf, per scan answered
    published: int
    drain_s: float  # from the last scan until every candidate was settled
    revisits: int
    points_per_scan: int


def generate(seed: int, scans: int, beams: int, revisits: int):
    """(clouds (N, 3) list, odometry (N, 4, 4) with drift, stamps (N,), revisit count) of a drive."""
    from tqdm import tqdm

    from predator_ros.data.synthetic import count_revisit_events, plan_drive

    drive = plan_drive(seed, scans, "grid", beams, min_revisits=revisits)
    bias = from_xyz_rpy(0.005, 0.0, 0.0, 0.0, 0.0, np.radians(0.02))  # 0.5 % scale, 0.02 deg per ~1 m
    odometry = [drive.poses[0]]
    for a, b in zip(drive.poses[:-1], drive.poses[1:]):
        odometry.append(odometry[-1] @ invert(a) @ b @ bias)
    clouds = [drive.scan(i)[:, :3] for i in tqdm(range(scans), desc="generating scans", unit="scan")]
    return clouds, np.array(odometry), START_STAMP + np.arange(scans) * PERIOD_S, count_revisit_events(drive.revisits)


def start_registrar(namespace: str, parameters: list[str], log) -> subprocess.Popen:
    """A registrar in `namespace` with the parameters ("name:=value") as its own process, from this checkout (python
    -m predator_ros.ros.registrar_node), its output to `log`."""
    arguments = [*(a for parameter in parameters for a in ("-p", parameter)), "-r", f"__ns:={namespace}"]
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    return subprocess.Popen(
        [sys.executable, "-m", "predator_ros.ros.registrar_node", "--ros-args", *arguments],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )  # a file: a full pipe would block it


def wait_until_up(ready, process: subprocess.Popen, log) -> None:
    """Until `ready()` (the node's subscriptions and services seen), at most 60 s; then discovery settles."""
    deadline = time.monotonic() + 60
    while not ready():
        if time.monotonic() > deadline or process.poll() is not None:
            raise RuntimeError(f"the registrar did not come up:\n{Path(log.name).read_text()}")
        time.sleep(0.1)
    time.sleep(1.0)  # let discovery settle both ways (the /tf and stats subscriptions)


def start_node(namespace: str, method: str, kiss_icp: bool, extra: list[str], log) -> subprocess.Popen:
    parameters = [f"verification.method:={method}", "reliability:=reliable", f"report_period_s:={STATS_PERIOD_S}"]
    parameters += ["transform_tolerance:=0.0", "loop.min_time_gap:=10.0"]
    if not kiss_icp:
        # A sample lost on the transport stalls a reliable stream until Fast DDS resends it (~2 s here,
        # seen with 600 kB clouds alongside): let scans wait that long for their odometry.
        parameters += ["odometry_topic:=odom", f"odometry.hold_time:={ODOMETRY_HOLD_S}"]
    return start_registrar(namespace, [*parameters, *extra], log)


def settled(stats: dict) -> bool:
    """Every candidate so far verified or dropped for a counted reason, and none waiting."""
    counts, dropped = stats.get("counts", {}), stats.get("dropped", {})
    done = counts.get("verified", 0) + sum(
        v
        for k, v in dropped.items()
        if k.startswith(("queue_full", "suppressed_after_loop", "evicted_before_verification"))
    )
    return done >= counts.get("candidates", 0) and stats.get("node", {}).get("queue_length", 1) == 0


def run_node_benchmark(config: NodeBenchmarkConfig) -> NodeBenchmarkRun:
    from predator_ros.ros.node_probe import NodeProbe

    clouds, odometry, stamps, revisits = generate(config.seed, config.scans, config.beams, config.revisits)
    # Messages built up front, so the replay loop only publishes.
    built = [
        (NodeProbe.cloud(points, stamp), NodeProbe.odometry_message(T, output_nanoseconds(stamp)))
        for points, T, stamp in zip(clouds, odometry, stamps)
    ]
    namespace = f"/bench_{uuid.uuid4().hex[:8]}"
    log = tempfile.NamedTemporaryFile("w+", prefix="registrar_", suffix=".log")
    process = start_node(namespace, config.method, config.kiss_icp, config.params, log)
    probe = NodeProbe(namespace)
    try:
        wait_until_up(
            lambda: (
                probe.points.get_subscription_count() > 0
                and (config.kiss_icp or probe.odometry.get_subscription_count() > 0)
            ),
            process,
            log,
        )
        published, start = [], time.perf_counter()
        for i, (cloud, odom) in enumerate(built):
            time.sleep(max(0.0, start + i * PERIOD_S - time.perf_counter()))
            if not config.kiss_icp:
                probe.odometry.publish(odom)
            sent = time.perf_counter()
            probe.points.publish(cloud)
            published.append((cloud.header.stamp.sec * 10**9 + cloud.header.stamp.nanosec, sent))
        # Drained: candidates settled and no scan taken in for two ~/stats periods (lost ones never come).
        end, received, quiet_since = time.perf_counter(), -1, time.perf_counter()
        while time.perf_counter() - end < config.drain_timeout:
            now, node = time.perf_counter(), probe.stats.get("node", {})
            if node.get("clouds_received") != received:
                received, quiet_since = node.get("clouds_received"), now
            elif settled(probe.stats) and now - quiet_since > 2 * STATS_PERIOD_S:
                break
            time.sleep(0.1)
        drain_s = time.perf_counter() - end  # to within the two stats periods of the check
        time.sleep(1.0)  # one more stats message with the final counts
        latencies = np.array([probe.tf_arrival[ns] - sent for ns, sent in published if ns in probe.tf_arrival])
        return NodeBenchmarkRun(
            probe.stats, latencies, len(published), drain_s, revisits, int(np.mean([len(c) for c in clouds]))
        )
    finally:
        probe.close()
        process.terminate()
        process.wait(timeout=60)


# Stages of the scan thread, as the pipeline times them (mapping/pipeline.py).
SCAN_STAGES = (
    ("odometry", "odometry"),
    ("voxelise", "keyframe voxelising"),
    ("place_recognition", "place description"),
    ("candidates", "candidate search"),
)


def _ms(stats: dict, stage: str) -> str:
    timing = stats.get("timings", {}).get(stage)
    if not timing:
        return "n/a"
    return f"{1e3 * timing['median_s']:.0f} / {1e3 * timing['p95_s']:.0f} ms (n={timing['count']})"


def markdown(config: NodeBenchmarkConfig, run: NodeBenchmarkRun) -> str:
    stats, node, latencies, published = run.stats, run.stats.get("node", {}), run.latencies, run.published
    counts, dropped = stats.get("counts", {}), stats.get("dropped", {})
    scan_p95 = stats.get("timings", {}).get("scan_callback", {}).get("p95_s", np.inf)
    lost = {k: v for k, v in dropped.items() if k.startswith(("queue_full", "no_odometry", "odometry_gap"))}
    behind = [
        text
        for failed, text in (
            (
                node.get("clouds_received") != published,
                f"{node.get('clouds_received')} of {published} scans reached the node",
            ),
            (len(latencies) != published, f"{len(latencies)} of {published} scans answered on /tf"),
            (scan_p95 >= PERIOD_S, f"scan callback p95 {1e3 * scan_p95:.0f} ms >= the 100 ms scan period"),
            (bool(lost), f"dropped {lost}"),
        )
        if failed
    ]
    odometry = "KISS-ICP in the node" if config.kiss_icp else f"odometry topic (odometry.hold_time {ODOMETRY_HOLD_S} s)"
    lines = [
        f"Drive: {published} scans at 10 Hz, {config.beams}-beam LiDAR (~{run.points_per_scan} points/scan), "
        f"{run.revisits} revisit events, seed {config.seed}; {odometry}; verification `{config.method}`",
        "",
        "| measure | median / p95 |",
        "| --- | --- |",
        f"| scan callback (backlog wait, decode, odometry, keyframe, candidates) | {_ms(stats, 'scan_callback')} |",
        *(
            f"| - of which {what} | {_ms(stats, stage)} |"
            for stage, what in SCAN_STAGES
            if stats.get("timings", {}).get(stage)
        ),
        f"| odometry-edge ICP per keyframe (verification worker) | {_ms(stats, 'odometry_edge')} |",
        f"| scan published -> its map -> odom on /tf | {1e3 * np.median(latencies):.0f} / "
        f"{1e3 * np.percentile(latencies, 95):.0f} ms (n={len(latencies)}) |"
        if len(latencies)
        else "| /tf | none |",
        f"| verification per candidate (`{config.method}`) | {_ms(stats, 'verify')} |",
        f"| PREDATOR encoding per keyframe | {_ms(stats, 'encode')} |" if config.method == "predator" else None,
        f"| candidate latency (queue wait + verification) | {_ms(stats, 'candidate_latency')} |",
        "",
        f"Counts: {published} scans published, {node.get('clouds_received')} received (odometry: "
        f"{node.get('odometry_received')}), {counts.get('keyframes', 0)} "
        f"keyframes, {counts.get('candidates', 0)} candidates, {counts.get('verified', 0)} verified, "
        f"{counts.get('accepted', 0)} accepted; dropped {dropped or 'nothing'}; queue drained {run.drain_s:.1f} s "
        f"after the last scan.",
        "**Kept up: yes** (every scan reached the node and was processed within the scan period; no scan or "
        "candidate dropped)"
        if not behind
        else f"**Kept up: no**: {'; '.join(behind)}.",
    ]
    return "\n".join(line for line in lines if line is not None) + "\n"


NODE_INTRO = "A generated drive replayed in real time into the `registrar` (predator-ros benchmark node)."


def command(
    scans: Annotated[int, typer.Option(help="scans replayed at 10 Hz (300 = 30 s)")] = 300,
    beams: Annotated[Literal[64, 32, 16], typer.Option(help="LiDAR preset")] = 32,
    seed: Annotated[int, typer.Option(help="world and drive seed")] = 3,
    revisits: Annotated[int, typer.Option(help="revisit events the drive must have")] = 2,
    method: Annotated[Literal["predator", "fpfh_ransac", "icp", "gicp"], typer.Option()] = "fpfh_ransac",
    kiss_icp: Annotated[bool, typer.Option("--kiss-icp", help="no odometry topic: the node runs KISS-ICP")] = False,
    param: Annotated[
        list[str] | None,
        typer.Option(
            metavar="NAME:=VALUE", help="another registrar parameter, e.g. loop.max_candidates:=1 (repeatable)"
        ),
    ] = None,
    drain_timeout: Annotated[float, typer.Option(help="max wait for the queue after the drive")] = 120.0,
    write: Annotated[
        Path | None, typer.Option(help="write the result as the 'Node' section of this Markdown file")
    ] = None,
) -> int:
    report = Report("benchmark node", given_argv())
    config = NodeBenchmarkConfig(scans, beams, seed, revisits, method, kiss_icp, param or [], drain_timeout)
    text = report.section(markdown(config, run_node_benchmark(config)))
    print(text)
    if write:
        odometry = "KISS-ICP odometry" if kiss_icp else "odometry topic"
        title = ", ".join([f"`{method}`", odometry, f"{beams} beams", *(f"`{p}`" for p in config.params)])
        if "\n## Node\n" not in (write.read_text() if write.is_file() else ""):
            write_section(write, "## Node", NODE_INTRO)  # the section's reading, once written, stays
        report.write(write, f"### {title}", text, parent="## Node")
    return 0


main = tool(command)
