"""The `registrar` node as shipped so far: counts clouds, survives bad ones, stops cleanly on signals."""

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
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from predator_ros.ros.conversions import array_to_pointcloud2
from predator_ros.ros.registrar_node import RegistrarNode

REGISTRAR = str(Path(sysconfig.get_path("scripts")) / "registrar")
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class OutputLines:
    """Collects a subprocess's output lines in a thread, so a test can wait for one."""

    def __init__(self, process: subprocess.Popen):
        self.lines: list[str] = []
        self._thread = threading.Thread(target=lambda: self.lines.extend(iter(process.stdout.readline, "")),
                                        daemon=True)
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
    process = subprocess.Popen([REGISTRAR, "--ros-args", *ros_args], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    return process, OutputLines(process)


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_installed_registrar_counts_clouds_from_another_process_and_stops_on_signal(
        stop_signal, make_node, spin_until, unique_topic):
    process, output = start_registrar("-p", "report_period_s:=0.2", "-r", f"points:={unique_topic}")
    try:
        publisher = make_node("lidar").create_publisher(PointCloud2, unique_topic, RELIABLE)
        assert spin_until(lambda: publisher.get_subscription_count() == 1, timeout_s=20), output.text()
        points = np.random.default_rng(0).uniform(-40, 40, (120_000, 3))
        points[:1000, 0] = np.nan  # non-finite points are not counted
        for _ in range(2):
            publisher.publish(array_to_pointcloud2(points, frame_id="lidar"))
        assert wait_for(lambda: "received 2 clouds (238000 finite points)" in output.text()), output.text()
        assert f"listening on {unique_topic} (reliable, depth 10)" in output.text()
    finally:
        process.send_signal(stop_signal)
        process.wait(timeout=20)
    text = output.until_closed()
    assert process.returncode == 0, text
    assert "received 2 clouds" in text.splitlines()[-1], "no final summary"
    assert "Traceback" not in text and "Failed to publish" not in text, text


def test_bad_parameter_value_exits_with_a_clear_message():
    process, output = start_registrar("-p", "reliability:=sometimes")
    assert process.wait(timeout=20) != 0
    text = output.until_closed()
    assert "registrar: parameter reliability must be one of ['best_effort', 'reliable'], got 'sometimes'" in text
    assert "Traceback" not in text


def test_malformed_clouds_are_skipped_and_counted(make_node, spin_until, unique_topic):
    registrar = make_node(RegistrarNode, cli_args=["--ros-args", "-r", f"points:={unique_topic}"],
                          parameter_overrides=[Parameter("reliability", value="best_effort")])
    publisher = make_node("lidar").create_publisher(PointCloud2, unique_topic, RELIABLE)
    assert spin_until(lambda: publisher.get_subscription_count() == 1)
    broken = array_to_pointcloud2(np.zeros((10, 3)))
    broken.fields = broken.fields[:2]  # no z
    publisher.publish(broken)
    assert spin_until(lambda: registrar.clouds_rejected == 1)
    publisher.publish(array_to_pointcloud2(np.ones((10, 3))))
    assert spin_until(lambda: registrar.clouds_received == 1)
    assert (registrar.clouds_rejected, registrar.points_received) == (1, 10)


def test_incompatible_publisher_qos_is_reported(make_node, spin_until, unique_topic):
    process, output = start_registrar("-r", f"points:={unique_topic}")  # reliable subscription
    try:
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        quiet = PublisherEventCallbacks(incompatible_qos=lambda event: None)  # only the registrar's report matters
        make_node("lidar").create_publisher(PointCloud2, unique_topic, best_effort, event_callbacks=quiet)
        assert spin_until(lambda: "incompatible QoS (policy RELIABILITY); try reliability:=best_effort"
                          in output.text(), timeout_s=20), output.text()
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=20)
