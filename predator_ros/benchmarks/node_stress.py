"""Flood a `registrar` process with LiDAR clouds, mix bad ones in, call its services during the flood, and
report what became of every cloud (processed, shed, refused, lost), the node's RSS over time, service
latency percentiles and how long SIGINT takes to stop it.

The node runs as its own process (python -m predator_ros.ros.registrar_node, KISS-ICP odometry unless
--odometry), so its threads compete as in the field; clouds are a generated 64-beam drive, published
back to back at --rate. Bad clouds, every --bad-every-th: stamp sec=-5, stamp sec=2^31-1, 1e38
coordinates, one point, 5000 identical points, duplicate x fields, and once a 2-million-point random cube.

Example (the command behind docs/BENCHMARKS.md, section Reliability):
    predator-ros benchmark stress --rate 50 --duration 30 --write docs/BENCHMARKS.md
"""

from __future__ import annotations

import os
import re
import signal
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated, Literal

import numpy as np
import typer

from predator_ros.benchmarks.node import STATS_PERIOD_S, start_registrar, wait_until_up
from predator_ros.benchmarks.results import Report
from predator_ros.tool import given_argv, tool

MAX_GROWTH_MB, SETTLE_GROWTH_MB = 1536, 100  # issue 24's bounds
SECTION = "## Reliability"


def drive_clouds(beams: int, count: int = 40, points: int = 0) -> list[np.ndarray]:
    from predator_ros.data.synthetic import STYLES, plan_drive

    drive = plan_drive(5, count, replace(STYLES["grid"], cells=(2, 2), block=(60.0, 75.0)), beams, scan_spacing=1.0)
    clouds = [drive.scan(i)[:, :3].astype(np.float32) for i in range(count)]
    return [resized(cloud, points, seed) for seed, cloud in enumerate(clouds)] if points else clouds


def resized(cloud: np.ndarray, points: int, seed: int) -> np.ndarray:
    """`cloud` with `points` points: every k-th, or all plus 1 cm jittered copies of random ones."""
    if len(cloud) >= points:
        return cloud[np.linspace(0, len(cloud) - 1, points).astype(int)]
    rng = np.random.default_rng(seed)
    extra = cloud[rng.integers(0, len(cloud), points - len(cloud))] + rng.normal(0, 0.01, (points - len(cloud), 3))
    return np.vstack([cloud, extra.astype(np.float32)])


def call_repeatedly(client, request, period: float, stop: threading.Event, latencies: list, answers: list):
    """Call every `period` s (after the previous answer) until stopped; record latency and answer text."""
    while not stop.is_set():
        start = time.perf_counter()
        future = client.call_async(request)
        while not future.done() and not stop.is_set():
            time.sleep(0.0005)
        if future.done():
            latencies.append(time.perf_counter() - start)
            answers.append(future.result().message)
        stop.wait(max(0.0, period - (time.perf_counter() - start)))


def rss_mb(pid: int) -> float:
    """RSS of the process and all its descendants (KISS-ICP, the registration workers), MB."""
    return sum(process_rss_mb(pid))


def process_rss_mb(pid: int) -> list[float]:
    """RSS of the process, then of each of its descendants, MB."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
        sizes = [int(re.search(r"VmRSS:\s+(\d+) kB", text).group(1)) / 1024]
        for task in Path(f"/proc/{pid}/task").iterdir():
            for child in (task / "children").read_text().split():
                sizes += process_rss_mb(int(child))
    except (OSError, AttributeError):  # a process that just exited
        return []
    return sizes


def percentiles(values: list[float]) -> str:
    if not values:
        return "none answered"
    ms = 1e3 * np.asarray(values)
    return (
        f"p50 {np.percentile(ms, 50):.1f} / p95 {np.percentile(ms, 95):.1f} / p99 {np.percentile(ms, 99):.1f}"
        f" / max {ms.max():.1f} ms (n={len(ms)})"
    )


def run(args) -> dict:
    from predator_ros.geometry.transforms import from_xyz_rpy
    from predator_ros.ros.node_probe import NodeProbe, bad_clouds

    drive = drive_clouds(args.beams, points=args.points)
    clouds = [NodeProbe.cloud(points) for points in drive]
    bad, cube = bad_clouds(), NodeProbe.cloud(np.random.default_rng(1).uniform(-50, 50, (2_000_000, 3)))
    namespace = f"/stress_{uuid.uuid4().hex[:8]}"
    log = tempfile.NamedTemporaryFile("w+", prefix="registrar_", suffix=".log")
    parameters = ["verification.method:=fpfh_ransac", f"reliability:={args.reliability}"]
    parameters += [f"report_period_s:={STATS_PERIOD_S}", *(["odometry_topic:=odom"] if args.odometry else [])]
    process = start_registrar(namespace, parameters, log)
    probe = NodeProbe(namespace, args.reliability, depth=10)
    result: dict = {"kinds": {}, "rss_mb": [], "points": round(np.mean([len(points) for points in drive]))}
    try:
        wait_until_up(
            lambda: probe.points.get_subscription_count() > 0 and probe.cheap.service_is_ready(), process, log
        )
        result["rss_mb"].append((0.0, rss_mb(process.pid)))
        stop = threading.Event()
        cheap_latency, cheap_answers, heavy_latency, heavy_answers = [], [], [], []
        heavy_request = probe.clouds_request(clouds[0], clouds[1])
        callers = [
            threading.Thread(
                target=call_repeatedly,
                daemon=True,
                args=(
                    probe.cheap,
                    probe.unknown_keyframes_request(),
                    args.cheap_period,
                    stop,
                    cheap_latency,
                    cheap_answers,
                ),
            )
        ]
        if args.heavy_period > 0:
            callers.append(
                threading.Thread(
                    target=call_repeatedly,
                    daemon=True,
                    args=(probe.heavy, heavy_request, args.heavy_period, stop, heavy_latency, heavy_answers),
                )
            )
        for caller in callers:
            caller.start()
        result["load_at_start"] = os.getloadavg()[0]
        start, published, good, stamp = time.perf_counter(), 0, 0, 1000.0
        total = int(args.rate * args.duration)
        for i in range(total):
            time.sleep(max(0.0, start + i / args.rate - time.perf_counter()))
            stamp += 1.0 / args.rate
            if args.bad_every and i % args.bad_every == args.bad_every - 1:
                k = i // args.bad_every
                name, msg, fixed = ("2M random points", cube, None) if k == 3 else bad[k % len(bad)]
                result["kinds"][name] = result["kinds"].get(name, 0) + 1
            else:
                name, msg, fixed = "good", clouds[good % len(clouds)], None
                good += 1
            sec, nanosec = fixed or (int(stamp), int(round((stamp % 1) * 1e9)) % 1_000_000_000)
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            if args.odometry:
                probe.odometry.publish(
                    probe.odometry_message(from_xyz_rpy(good * 1.0, 0, 0, 0, 0, 0), sec * 10**9 + nanosec)
                )
            probe.points.publish(msg)
            published += 1
            if i % max(int(args.rate), 1) == 0:
                result["rss_mb"].append((time.perf_counter() - start, rss_mb(process.pid)))
        flood_s = time.perf_counter() - start
        result["kinds"]["good"] = good
        result["rss_flood_end"] = len(result["rss_mb"])  # samples before: during the flood
        for _ in range(int(args.settle)):  # the backlog drains (at most scan.backlog clouds); memory must not grow
            time.sleep(1.0)
            result["rss_mb"].append((time.perf_counter() - start, rss_mb(process.pid)))
        time.sleep(1.0)  # a last ~/stats comes
        stop.set()
        result["rss_processes"] = process_rss_mb(process.pid)
        result["rss_mb"].append((time.perf_counter() - start, rss_mb(process.pid)))
        result.update(
            published=published,
            flood_s=flood_s,
            stats=probe.stats,
            cheap=cheap_latency,
            heavy=heavy_latency,
            heavy_busy=sum(a.startswith("busy") for a in heavy_answers),
            cheap_ok=all(a.startswith("unknown keyframe id") for a in cheap_answers),
        )
        stopping = time.perf_counter()
        process.send_signal(signal.SIGINT)
        process.wait(timeout=60)
        result["sigint_s"] = time.perf_counter() - stopping
        result["returncode"] = process.returncode
        node_log = Path(log.name).read_text()
        result["traceback"] = node_log[node_log.find("Traceback") :][:3000] if "Traceback" in node_log else ""
        return result
    finally:
        probe.close()
        if process.poll() is None:
            process.kill()


def markdown(args: SimpleNamespace, result: dict) -> str:
    stats, node = result["stats"], result["stats"].get("node", {})
    counts, dropped, rejected = stats.get("counts", {}), stats.get("dropped", {}), node.get("rejected_inputs", {})
    published, taken, shed = result["published"], node.get("clouds_taken", 0), node.get("clouds_shed", 0)
    scans = counts.get("scans", 0)
    candidate_drops = ("queue_full", "suppressed_after_loop", "evicted_before_verification")
    dropped = {k: v for k, v in dropped.items() if not k.startswith(candidate_drops)}  # scans only
    processed = scans - sum(dropped.values())
    refused = sum(rejected.values()) - rejected.get("lost_in_transport", 0) - rejected.get("bad_odometry", 0)
    never = published - taken
    accounted = taken == shed + scans + refused + node.get("backlog_length", 0)
    rss = [mb for _, mb in result["rss_mb"]]
    during, after = rss[: result["rss_flood_end"]], rss[result["rss_flood_end"] :]
    cheap_p99 = np.percentile(result["cheap"], 99) if result["cheap"] else np.inf
    pathological = {
        k: v
        for k, v in dropped.items()
        if k in ("odometry_no_fit", "too_few_points", "empty_scan", "degenerate_extent", "stamp_not_increasing")
    }
    verdict = lambda ok: "pass" if ok else "FAIL"  # noqa: E731
    rows = [
        (
            "1. stamps sec=-5 / sec=2^31-1 never stop the node",
            rejected.get("bad_stamp", 0) > 0 and result["returncode"] == 0 and not result["traceback"],
            f"{rejected.get('bad_stamp', 0)} refused as bad_stamp, node alive to the end",
        ),
        (
            "4. cheap service call under the flood: p99 < 50 ms",
            cheap_p99 < 0.05 and result["cheap_ok"],
            percentiles(result["cheap"]),
        ),
        (
            "4. register_clouds during the flood answers (or says busy)",
            bool(result["heavy"]) or not args.heavy_period,
            f"{percentiles(result['heavy'])}, {result['heavy_busy']} busy" if args.heavy_period else "not called",
        ),
        (
            "4. every cloud accounted for: processed, shed, refused or lost",
            accounted,
            f"published {published}: never arrived {never} (middleware reported {node.get('clouds_lost_reported', 0)}"
            f", stamp gaps {node.get('clouds_missing_by_stamp', 0)}), shed {shed}, refused on arrival {refused}, "
            f"scans {scans} (processed {processed}, dropped {dict(dropped)})",
        ),
        (
            f"4. RSS (node + children) grows <= {MAX_GROWTH_MB} MB, flat (+<= {SETTLE_GROWTH_MB} MB) after the flood",
            max(rss) - rss[0] <= MAX_GROWTH_MB and max(after) - during[-1] <= SETTLE_GROWTH_MB,
            f"{rss[0]:.0f} MB at the start, max {max(during):.0f} MB during the flood, {during[-1]:.0f} MB at its end, "
            f"max {max(after):.0f} / {after[-1]:.0f} MB over the {len(after) - 1} s after (node "
            f"{result['rss_processes'][0]:.0f} MB, children {', '.join(f'{mb:.0f}' for mb in result['rss_processes'][1:])}"
            " MB)",
        ),
        ("5. pathological clouds refused before KISS-ICP", bool(pathological), str(pathological)),
        (
            "5. SIGINT stops the node within a few seconds",
            result["sigint_s"] < 5 and result["returncode"] == 0,
            f"{result['sigint_s']:.1f} s, exit {result['returncode']}",
        ),
        (
            "8. duplicate PointField names refused",
            rejected.get("malformed", 0) > 0,
            f"{rejected.get('malformed', 0)} malformed",
        ),
    ]
    lines = [
        f"The flood publisher runs on the same cores, so timings are upper bounds (load average "
        f"{result['load_at_start']:.1f} when the flood started).",
        "",
        f"Flood: {published} clouds in {result['flood_s']:.1f} s ({args.beams}-beam, {result['points']} points a "
        f"cloud, {args.reliability}), "
        f"{'odometry topic' if args.odometry else 'KISS-ICP in the node'}; mixed in: "
        + ", ".join(f"{name} x{count}" for name, count in result["kinds"].items() if name != "good"),
        "",
        "| case | result | measured |",
        "| --- | --- | --- |",
        *(f"| {case} | {verdict(ok)} | {text} |" for case, ok, text in rows),
    ]
    if result["traceback"]:
        lines += ["", "The node's log held a traceback:", "", "```", result["traceback"].rstrip(), "```"]
    return "\n".join(lines)


def command(
    rate: Annotated[float, typer.Option(help="clouds per second")] = 50.0,
    duration: Annotated[float, typer.Option(help="seconds of flood")] = 30.0,
    beams: Annotated[int, typer.Option(help="LiDAR beams of the generated drive")] = 64,
    points: Annotated[
        int,
        typer.Option(
            help="points per cloud: the drive's clouds thinned, or grown by 1 cm jittered copies of their points (0: "
            "as generated, ~103k for 64 beams)"
        ),
    ] = 0,
    bad_every: Annotated[int, typer.Option(help="every n-th cloud is a bad one (0: none)")] = 10,
    reliability: Annotated[Literal["best_effort", "reliable"], typer.Option()] = "best_effort",
    odometry: Annotated[
        bool, typer.Option("--odometry", help="publish odometry instead of KISS-ICP in the node")
    ] = False,
    cheap_period: Annotated[float, typer.Option(help="s between cheap service calls")] = 0.1,
    heavy_period: Annotated[float, typer.Option(help="s between register_clouds calls (0: none)")] = 3.0,
    settle: Annotated[float, typer.Option(help="s of RSS samples after the flood")] = 10.0,
    write: Annotated[Path | None, typer.Option(help="replace the Reliability section of this Markdown file")] = None,
) -> int:
    report = Report("benchmark stress", given_argv())
    args = SimpleNamespace(**locals())  # the options, as run() and markdown() read them
    text = report.section(markdown(args, run(args)))
    print(text)
    if write:
        report.write(write, SECTION, text)
    return 0


main = tool(command)

if __name__ == "__main__":
    sys.exit(main())
