#!/usr/bin/env python3
"""Replay a generated 10 Hz LiDAR drive in real time into a `registrar` process and report whether
it kept up: per-scan callback time, scan-to-/tf latency, per-candidate verification time and
candidate latency (queue wait + verification), median and p95, plus drops.

The drive (synthetic town, revisits, odometry from the ground truth with drift) is generated and
serialised before the clock starts; the node runs in its own process (python -m, from this
checkout), so only DDS and the node's own work are measured. Latency of a scan is from publishing it
to receiving the map -> odom transform the node publishes at the end of its callback (stamped with
the scan's stamp: transform_tolerance 0).

Example (the command behind the numbers in docs/BENCHMARKS.md, section Node):
    python launchless_scripts/benchmark_node.py --scans 300 --method fpfh_ransac --write docs/BENCHMARKS.md
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without install

from predator_ros.geometry.transforms import from_xyz_rpy, invert  # noqa: E402

PERIOD_S = 0.1  # 10 Hz
ODOMETRY_HOLD_S = 3.0
START_STAMP = 1000.0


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


def start_node(namespace: str, method: str, kiss_icp: bool, extra: list[str], log) -> subprocess.Popen:
    arguments = ["-p", f"verification.method:={method}", "-p", "reliability:=reliable", "-p", "report_period_s:=0.5",
                 "-p", "transform_tolerance:=0.0", "-p", "loop.min_time_gap:=10.0", "-r", f"__ns:={namespace}"]
    if not kiss_icp:
        # A sample lost on the transport stalls a reliable stream until Fast DDS resends it (~2 s here,
        # seen with 600 kB clouds alongside): let scans wait that long for their odometry.
        arguments += ["-p", "odometry_topic:=odom", "-p", f"odometry.hold_time:={ODOMETRY_HOLD_S}"]
    for parameter in extra:
        arguments += ["-p", parameter]
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    return subprocess.Popen([sys.executable, "-m", "predator_ros.ros.registrar_node", "--ros-args", *arguments],
                            env=env, stdout=log, stderr=subprocess.STDOUT)  # a file: a full pipe would block it


class Probe:
    """Publishes the drive; records /tf arrival per scan stamp, loop closures and the node's ~/stats."""

    def __init__(self, namespace: str):
        import rclpy
        from nav_msgs.msg import Odometry
        from predator_ros_interfaces.msg import LoopClosure
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2
        from std_msgs.msg import String
        from tf2_msgs.msg import TFMessage

        rclpy.init()
        self.node = rclpy.create_node("benchmark", namespace=namespace)
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.points = self.node.create_publisher(PointCloud2, "points", qos)
        self.odometry = self.node.create_publisher(Odometry, "odom", qos)
        self.tf_arrival: dict[int, float] = {}  # stamp (ns) -> arrival time
        self.loops, self.stats = [], {}
        self.node.create_subscription(TFMessage, "/tf", self._on_tf, qos)
        self.node.create_subscription(LoopClosure, "registrar/loop_closures", self.loops.append, qos)
        self.node.create_subscription(String, "registrar/stats", self._on_stats, qos)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_tf(self, msg) -> None:
        now = time.perf_counter()
        for transform in msg.transforms:
            self.tf_arrival.setdefault(transform.header.stamp.sec * 10**9 + transform.header.stamp.nanosec, now)

    def _on_stats(self, msg) -> None:
        self.stats = json.loads(msg.data)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def messages(clouds, odometry, stamps):
    """Serialisable messages built up front, so the replay loop only publishes."""
    from nav_msgs.msg import Odometry

    from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_pose, seconds_to_time

    built = []
    for points, T, stamp in zip(clouds, odometry, stamps):
        odom = Odometry(child_frame_id="velodyne")
        odom.header.frame_id, odom.header.stamp, odom.pose.pose = "odom", seconds_to_time(stamp), matrix_to_pose(T)
        built.append((array_to_pointcloud2(points, frame_id="velodyne", stamp=seconds_to_time(stamp)), odom))
    return built


def drained(stats: dict, published: int) -> bool:
    """Every scan taken in, and every candidate either verified or dropped for a counted reason."""
    counts, dropped = stats.get("counts", {}), stats.get("dropped", {})
    settled = counts.get("verified", 0) + sum(v for k, v in dropped.items() if k.startswith(
        ("queue_full", "suppressed_after_loop", "evicted_before_verification")))
    return stats.get("node", {}).get("clouds_received", 0) >= published and settled >= counts.get("candidates", 0)


def _ms(stats: dict, stage: str) -> str:
    timing = stats.get("timings", {}).get(stage)
    if not timing:
        return "n/a"
    return f"{1e3 * timing['median_s']:.0f} / {1e3 * timing['p95_s']:.0f} ms (n={timing['count']})"


def report(args, probe: Probe, published: list, drain_s: float, revisits: int, points_per_scan: int) -> str:
    stats, node = probe.stats, probe.stats.get("node", {})
    latencies = np.array([probe.tf_arrival[ns] - sent for ns, sent in published if ns in probe.tf_arrival])
    counts, dropped = stats.get("counts", {}), stats.get("dropped", {})
    scan_p95 = stats.get("timings", {}).get("scan_callback", {}).get("p95_s", np.inf)
    lost = {k: v for k, v in dropped.items() if k.startswith(("queue_full", "no_odometry", "odometry_gap"))}
    behind = [text for failed, text in (
        (node.get("clouds_received") != len(published), f"{node.get('clouds_received')} of {len(published)} "
                                                        "scans reached the node"),
        (len(latencies) != len(published), f"{len(latencies)} of {len(published)} scans answered on /tf"),
        (scan_p95 >= PERIOD_S, f"scan callback p95 {1e3 * scan_p95:.0f} ms >= the 100 ms scan period"),
        (bool(lost), f"dropped {lost}")) if failed]
    odometry = "KISS-ICP in the node" if args.kiss_icp else \
        f"odometry topic (odometry.hold_time {ODOMETRY_HOLD_S} s)"
    lines = [
        f"Command: `python launchless_scripts/benchmark_node.py {' '.join(args.argv)}`",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.1f} at the end (shared with other jobs), Python {platform.python_version()}",
        f"Drive: {len(published)} scans at 10 Hz, {args.beams}-beam LiDAR (~{points_per_scan} points/scan), "
        f"{revisits} revisit events, seed {args.seed}; {odometry}; verification `{args.method}`",
        "",
        "| measure | median / p95 |",
        "| --- | --- |",
        f"| scan callback (decode, odometry, keyframe, candidates) | {_ms(stats, 'scan_callback')} |",
        f"| scan published -> its map -> odom on /tf | {1e3 * np.median(latencies):.0f} / "
        f"{1e3 * np.percentile(latencies, 95):.0f} ms (n={len(latencies)}) |" if len(latencies) else "| /tf | none |",
        f"| verification per candidate (`{args.method}`) | {_ms(stats, 'verify')} |",
        f"| PREDATOR encoding per keyframe | {_ms(stats, 'encode')} |" if args.method == "predator" else None,
        f"| candidate latency (queue wait + verification) | {_ms(stats, 'candidate_latency')} |",
        "",
        f"Counts: {len(published)} scans published, {node.get('clouds_received')} received (odometry: "
        f"{node.get('odometry_received')}), {counts.get('keyframes', 0)} "
        f"keyframes, {counts.get('candidates', 0)} candidates, {counts.get('verified', 0)} verified, "
        f"{counts.get('accepted', 0)} accepted; dropped {dropped or 'nothing'}; queue drained {drain_s:.1f} s "
        f"after the last scan.",
        "**Kept up: yes** (every scan reached the node and was processed within the scan period; no scan or "
        "candidate dropped)" if not behind else f"**Kept up: no**: {'; '.join(behind)}.",
    ]
    return "\n".join(line for line in lines if line is not None) + "\n"


def write_section(path: Path, title: str, body: str) -> None:
    """Put `body` under '### title' in the '## Node' section of a shared Markdown file (replacing an
    earlier run of the same title), leaving every other section alone."""
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    found = re.search(r"^## Node\n.*?(?=^## |\Z)", text, re.S | re.M)
    section = found.group(0) if found else \
        "## Node\n\nA generated drive replayed in real time into the `registrar` (launchless_scripts/benchmark_node.py).\n"
    block = f"### {title}\n\n{body}\n"
    run = re.compile(rf"^### {re.escape(title)}\n.*?(?=^### |\Z)", re.S | re.M)
    section = run.sub(lambda _: block, section) if run.search(section) else section.rstrip() + "\n\n" + block
    path.write_text(text.replace(found.group(0), section) if found else text.rstrip() + "\n\n" + section)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=300, help="scans replayed at 10 Hz (default 300 = 30 s)")
    parser.add_argument("--beams", type=int, default=32, choices=[64, 32, 16], help="LiDAR preset (default 32)")
    parser.add_argument("--seed", type=int, default=3, help="world and drive seed")
    parser.add_argument("--revisits", type=int, default=2, help="revisit events the drive must have (default 2)")
    parser.add_argument("--method", default="fpfh_ransac", choices=["predator", "fpfh_ransac", "icp", "gicp"])
    parser.add_argument("--kiss-icp", action="store_true", help="no odometry topic: the node runs KISS-ICP")
    parser.add_argument("--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="another registrar parameter, e.g. loop.max_candidates:=1 (repeatable)")
    parser.add_argument("--drain-timeout", type=float, default=120.0, help="max wait for the queue after the drive")
    parser.add_argument("--write", type=Path, help="write the result as the 'Node' section of this Markdown file")
    args = parser.parse_args(argv)
    args.argv = sys.argv[1:] if argv is None else argv

    clouds, odometry, stamps, revisits = generate(args.seed, args.scans, args.beams, args.revisits)
    built = messages(clouds, odometry, stamps)
    namespace = f"/bench_{uuid.uuid4().hex[:8]}"
    log = tempfile.NamedTemporaryFile("w+", prefix="registrar_", suffix=".log")
    process = start_node(namespace, args.method, args.kiss_icp, args.param, log)
    probe = Probe(namespace)
    try:
        deadline = time.monotonic() + 60
        while probe.points.get_subscription_count() == 0 or (not args.kiss_icp and
                                                            probe.odometry.get_subscription_count() == 0):
            if time.monotonic() > deadline or process.poll() is not None:
                raise SystemExit(f"the registrar did not come up:\n{Path(log.name).read_text()}")
            time.sleep(0.1)
        time.sleep(1.0)  # let discovery settle both ways (the /tf and stats subscriptions)
        published, start = [], time.perf_counter()
        for i, (cloud, odom) in enumerate(built):
            time.sleep(max(0.0, start + i * PERIOD_S - time.perf_counter()))
            if not args.kiss_icp:
                probe.odometry.publish(odom)
            sent = time.perf_counter()
            probe.points.publish(cloud)
            published.append((cloud.header.stamp.sec * 10**9 + cloud.header.stamp.nanosec, sent))
        end = time.perf_counter()
        while time.perf_counter() - end < args.drain_timeout and not drained(probe.stats, len(published)):
            time.sleep(0.2)
        drain_s = time.perf_counter() - end
        time.sleep(1.0)  # one more stats message with the final counts
        body = report(args, probe, published, drain_s, revisits, int(np.mean([len(c) for c in clouds])))
    finally:
        probe.close()
        process.terminate()
        process.wait(timeout=60)
    print(body)
    if args.write:
        odometry = "KISS-ICP odometry" if args.kiss_icp else "odometry topic"
        title = ", ".join([f"`{args.method}`", odometry, f"{args.beams} beams", *(f"`{p}`" for p in args.param)])
        write_section(args.write, title, body)
        print(f"wrote the Node section of {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
