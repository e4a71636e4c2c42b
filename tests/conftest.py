"""Shared test setup: DDS stays on this machine, in a domain of this test session, with real rclpy.

The environment is fixed at import time, before any test creates an rclpy context, because the
middleware reads it then; subprocesses started by tests inherit it.

The `slow` marker comes from measured durations: tests/durations.json holds each test's seconds (setup,
call and teardown; a module fixture's setup counts for the test that builds it) and a test above
SLOW_S is marked slow. Refresh the file after adding or changing tests, with one command (the whole
suite, or the files given; the tests that ran replace their entries, the others are kept):

    nice -n 5 python -m pytest -p no:cacheprovider tests -m "" --store-durations

A test not in the file yet is not marked; the run above adds it.
"""

from __future__ import annotations

import json
import os
import sys
import time
import uuid
from pathlib import Path

import pytest

# `make test` sets these; running pytest directly gets the same isolation.
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


@pytest.fixture
def ros_context():
    """An initialised rclpy context of its own, shut down after the test."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_executor(ros_context):
    """A single-threaded executor on ros_context; nodes made by make_node are added to it."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=ros_context)
    yield executor
    executor.shutdown()


@pytest.fixture
def make_node(ros_context, ros_executor):
    """make_node("name") or make_node(NodeSubclass, **kwargs): a node in ros_context, spun by
    ros_executor and destroyed after the test."""
    from rclpy.node import Node

    nodes = []

    def factory(name_or_class, **kwargs):
        if isinstance(name_or_class, str):
            node = Node(name_or_class, context=ros_context, **kwargs)
        else:
            node = name_or_class(context=ros_context, **kwargs)
        ros_executor.add_node(node)
        nodes.append(node)
        return node

    yield factory
    for node in nodes:
        ros_executor.remove_node(node)
        node.destroy_node()


@pytest.fixture
def spin_until(ros_executor):
    """spin_until(predicate, timeout_s=10) spins the executor until predicate() is true; returns it."""

    def spin(predicate, timeout_s: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            ros_executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    return spin


@pytest.fixture
def unique_topic():
    """A topic name no other test (or concurrent test session) uses."""
    return f"/test_{uuid.uuid4().hex[:12]}"


# Markers (registered in setup.cfg), set here so a test file needs no decorator:
#   ros      talks to rclpy/DDS (the module uses rclpy or the node harness, or the test a ROS fixture)
#   weights  loads the shipped PREDATOR weights (by file)
#   slow     measured above SLOW_S (tests/durations.json); `make test-fast` runs -m "not slow"
ROS_FIXTURES = {"ros_context", "ros_executor", "make_node", "spin_until"}
WEIGHTS_FILES = {
    "test_registration_shipped_weights.py",
    "test_mapping_false_loops.py",
    "test_ros_node_predator.py",
    "test_mapping_place_recognition.py",
    "test_replay_evaluation.py",
    "test_replay_multi_session.py",
    "test_data_real_scans.py",
    "test_adapt.py",
}
DURATIONS = Path(__file__).with_name("durations.json")
SLOW_S = 10.0


def pytest_addoption(parser):
    parser.addoption("--store-durations", action="store_true", help=f"write the tests' seconds into {DURATIONS}")


MEASURED: dict[str, float] = {}  # nodeid -> seconds in this run (setup + call + teardown)


def pytest_runtest_logreport(report):
    MEASURED[report.nodeid] = MEASURED.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session):
    if session.config.getoption("--store-durations") and MEASURED:
        stored = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
        stored |= {nodeid: round(seconds, 2) for nodeid, seconds in MEASURED.items()}
        DURATIONS.write_text(json.dumps(dict(sorted(stored.items())), indent=0) + "\n")


def pytest_collection_modifyitems(config, items):
    durations = json.loads(DURATIONS.read_text()) if DURATIONS.is_file() else {}
    sources = {}
    for item in items:
        path = item.path
        if path not in sources:
            sources[path] = path.read_text()
        if ROS_FIXTURES & set(item.fixturenames) or "rclpy" in sources[path] or "ros_node_harness" in sources[path]:
            item.add_marker(pytest.mark.ros)
        if path.name in WEIGHTS_FILES:
            item.add_marker(pytest.mark.weights)
        if durations.get(item.nodeid, 0.0) > SLOW_S:
            item.add_marker(pytest.mark.slow)
