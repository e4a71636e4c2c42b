"""`make demo` for now: the registrar node receives generated scans over loopback DDS.

This is the smallest end-to-end path that exists yet (publisher -> DDS -> registrar -> decoded
points); the loop-closure demo of later issues replaces it.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from predator_ros.ros.conversions import array_to_pointcloud2, seconds_to_time
from predator_ros.ros.registrar_node import RegistrarNode

TOPIC = "/demo/points"


def ring_scan(rng: np.random.Generator, beams: int = 32, columns: int = 1024, max_range: float = 60.0) -> np.ndarray:
    """A spinning-LiDAR-like organised scan of a flat ground (sensor 1.8 m up); rays that miss are NaN."""
    elevation = np.radians(np.linspace(-25.0, 15.0, beams))[:, None]
    azimuth = np.linspace(-np.pi, np.pi, columns, endpoint=False)[None, :]
    with np.errstate(divide="ignore"):
        ranges = np.where(elevation < 0, -1.8 / np.sin(elevation), np.inf) + rng.normal(0, 0.02, (beams, columns))
    ranges[ranges > max_range] = np.nan
    horizontal = ranges * np.cos(elevation)
    return np.stack([horizontal * np.cos(azimuth), horizontal * np.sin(azimuth),
                     ranges * np.sin(elevation)], axis=-1).reshape(-1, 3)


def main(scans: int = 10) -> int:
    rclpy.init()
    executor = SingleThreadedExecutor()
    # FPFH: no PREDATOR weights are shipped yet; reliable: 32k-point clouds, none may be lost.
    registrar = RegistrarNode(cli_args=["--ros-args", "-r", f"points:={TOPIC}"], parameter_overrides=[
        Parameter("verification.method", value="fpfh_ransac"), Parameter("reliability", value="reliable")])
    lidar = rclpy.create_node("demo_lidar")
    publisher = lidar.create_publisher(PointCloud2, TOPIC, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    for node in (registrar, lidar):
        executor.add_node(node)
    rng = np.random.default_rng(0)
    try:
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        sent_points = 0
        start = time.monotonic()
        for i in range(scans):
            scan = ring_scan(rng)
            sent_points += int(np.isfinite(scan).all(axis=1).sum())
            publisher.publish(array_to_pointcloud2(scan, frame_id="lidar", stamp=seconds_to_time(i * 0.1)))
            deadline = time.monotonic() + 10.0
            while registrar.clouds_received <= i and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
        elapsed = time.monotonic() - start
        print(f"published {scans} scans ({sent_points} finite points) on {TOPIC}; registrar {registrar.summary()} "
              f"in {elapsed:.2f} s")
        ok = registrar.clouds_received == scans and registrar.points_received == sent_points
        print("demo OK: every scan arrived and decoded" if ok else "demo FAILED: scans were lost or mis-decoded")
        return 0 if ok else 1
    finally:
        executor.shutdown()
        registrar.destroy_node()
        lidar.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
