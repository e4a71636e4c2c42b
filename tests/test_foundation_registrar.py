"""The installed `registrar` executable as a process: it takes clouds from another process, stops
cleanly on signals with a final summary, refuses bad parameters (and missing weights) with a one-line
reason, starts from the shipped params file, and reports an incompatible publisher QoS."""

from __future__ import annotations

import signal
import subprocess
import sysconfig
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from predator_ros.ros.conversions import array_to_pointcloud2

REGISTRAR = str(Path(sysconfig.get_path("scripts")) / "registrar")
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
PARAMS_FILE = str(Path(__file__).resolve().parents[1] / "config" / "registrar.yaml")
# FPFH keeps these process tests light, and the odometry topic (never published here) keeps scans cheap.
FPFH = ("-p", "verification.method:=fpfh_ransac", "-p", "odometry_topic:=odom")


class OutputLines:
    """Collects a subprocess's output lines in a thread, so a test can wait for one."""

    def __init__(self, process: subprocess.Popen):
        self.lines: list[str] = []
        self._thread = threading.Thread(
            target=lambda: self.lines.extend(iter(process.stdout.readline, "")), daemon=True
        )
        self._thread.start()

    def text(self) -> str:
        return "".join(self.lines)

    def until_closed(self, timeout_s: float = 20.0) -> str:
        self._thread.join(timeout_s)
        return self.text()


def wait_for(predicate, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.05)
    return bool(predicate())


def start_registrar(*ros_args: str) -> tuple[subprocess.Popen, OutputLines]:
    process = subprocess.Popen(
        [REGISTRAR, "--ros-args", *ros_args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    return process, OutputLines(process)


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_installed_registrar_takes_clouds_from_another_process_and_stops_on_signal(
    stop_signal, make_node, spin_until, unique_topic
):
    process, output = start_registrar(
        *FPFH, "-p", "report_period_s:=0.2", "-p", "reliability:=reliable", "-r", f"points:={unique_topic}"
    )
    try:
        publisher = make_node("lidar").create_publisher(PointCloud2, unique_topic, RELIABLE)
        assert spin_until(lambda: publisher.get_subscription_count() == 1, timeout_s=30), output.text()
        points = np.random.default_rng(0).uniform(-40, 40, (120_000, 3))
        points[:1000, 0] = np.nan  # non-finite points are not counted
        for _ in range(2):
            publisher.publish(array_to_pointcloud2(points, frame_id="lidar"))
        assert wait_for(lambda: "received 2 clouds (238000 finite points)" in output.text()), output.text()
        assert (
            f"listening on {unique_topic} (reliable, depth 10), odometry from /odom, verification fpfh_ransac"
            in output.text()
        )
    finally:
        process.send_signal(stop_signal)
        process.wait(timeout=30)
    text = output.until_closed()
    assert process.returncode == 0, text
    assert "received 2 clouds" in text.splitlines()[-1], "no final summary"
    assert "Traceback" not in text and "Failed to publish" not in text, text


@pytest.mark.parametrize(
    "arguments, message",
    [
        (
            ("-p", "reliability:=sometimes"),
            "registrar: parameter reliability: 'sometimes' is not one of best_effort, reliable",
        ),
        (("-p", "loop.search_radius:=-3.0"), "registrar: parameter loop.search_radius (Candidates lie within"),
        (
            ("-p", "verification.weights:=/nonexistent/weights.pt"),
            "registrar: PREDATOR weights not found at /nonexistent/weights.pt",
        ),
        (
            ("-p", "verification.device:=cuda:99"),
            "registrar: verification.method predator: verification.device 'cuda:99'",
        ),
        (("-p", "loop.max_search_radius:=10.0"), "registrar: parameter loop: need search_radius (25.0) <= max_search"),
        (("-p", "verification.device:="), "registrar: failed to initialize rcl: Couldn't parse parameter override"),
    ],
)
def test_bad_start_exits_with_a_one_line_reason(arguments, message):
    process, output = start_registrar(*arguments)
    assert process.wait(timeout=30) != 0
    text = output.until_closed()
    assert message in text and "Traceback" not in text, text


def test_default_start_verifies_with_the_shipped_weights(unique_topic):
    process, output = start_registrar("-r", f"points:={unique_topic}")
    try:
        assert wait_for(lambda: f"listening on {unique_topic}" in output.text(), timeout_s=60), output.text()
        assert "verification predator" in output.text(), output.text()
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=30)
    assert process.returncode == 0 and "Traceback" not in output.until_closed(), output.text()


def test_starts_from_the_shipped_params_file(make_node, spin_until, unique_topic):
    process, output = start_registrar("--params-file", PARAMS_FILE, *FPFH, "-r", f"points:={unique_topic}")
    try:
        publisher = make_node("lidar").create_publisher(PointCloud2, unique_topic, RELIABLE)
        assert spin_until(lambda: publisher.get_subscription_count() == 1, timeout_s=30), output.text()
        assert wait_for(lambda: f"listening on {unique_topic} (best_effort, depth 10)" in output.text()), output.text()
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=30)
    assert process.returncode == 0, output.until_closed()


def test_incompatible_publisher_qos_is_reported(make_node, spin_until, unique_topic):
    process, output = start_registrar(*FPFH, "-p", "reliability:=reliable", "-r", f"points:={unique_topic}")
    try:
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        quiet = PublisherEventCallbacks(incompatible_qos=lambda event: None)  # only the registrar's report matters
        make_node("lidar").create_publisher(PointCloud2, unique_topic, best_effort, event_callbacks=quiet)
        assert spin_until(
            lambda: "incompatible QoS (policy RELIABILITY); try reliability:=best_effort" in output.text(), timeout_s=30
        ), output.text()
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=30)
