"""Shared test setup: DDS stays on this machine, in a domain of this test session, with real rclpy.

The environment is fixed at import time, before any test creates an rclpy context, because the
middleware reads it then; subprocesses started by tests inherit it.
"""

from __future__ import annotations

import os
import sys
import time
import uuid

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


# Markers (registered in setup.cfg), set by file so a test file needs no decorator:
#   ros      talks to rclpy/DDS (the module uses rclpy or the node harness, or the test a ROS fixture)
#   weights  loads the shipped PREDATOR weights
#   slow     tens of seconds or more; `make test-fast` runs -m "not slow"
ROS_FIXTURES = {"ros_context", "ros_executor", "make_node", "spin_until"}
WEIGHTS_FILES = {
    "test_registration_shipped_weights.py",
    "test_mapping_false_loops.py",
    "test_ros_node_predator.py",
    "test_mapping_place_recognition.py",
    "test_replay_evaluation.py",
    "test_replay_multi_session.py",
    "test_real_scans.py",
    "test_training_adapt.py",
}
SLOW_FILES = {
    "test_foundation_colcon.py",
    "test_ros_node_benchmark.py",
    "test_replay_realtime.py",
    "test_reliability_fuzz.py",
    "test_reliability_node.py",
    "test_registration_shipped_weights.py",
    "test_mapping_false_loops.py",
    "test_ros_node_predator.py",
    "test_training_trainer.py",
    "test_training_overfit.py",
    "test_evaluation_registration_benchmark.py",
    "test_batch_ray.py",
    "test_mapping_multi_session.py",
    "test_replay_multi_session.py",
}


def pytest_collection_modifyitems(config, items):
    sources = {}
    for item in items:
        path = item.path
        if path not in sources:
            sources[path] = path.read_text()
        if ROS_FIXTURES & set(item.fixturenames) or "rclpy" in sources[path] or "ros_node_harness" in sources[path]:
            item.add_marker(pytest.mark.ros)
        if path.name in WEIGHTS_FILES:
            item.add_marker(pytest.mark.weights)
        if path.name in SLOW_FILES:
            item.add_marker(pytest.mark.slow)
