"""Issue 12: a cheap request is answered, and the scan path goes on, while a loop verification is in
progress. By construction, not by timing: the verification's registration runs in the node's verification
worker process, which the test freezes (SIGSTOP) in the middle of a requested verification."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
from registration_scene import scan, scan_pair, street_scene
from ros_node_harness import running_registrar, wait_for

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.registration import build
from predator_ros.registration.worker import RegistrationWorker
from predator_ros_interfaces.srv import RegisterKeyframes

PARAMETERS = {"verification.method": "fpfh_ransac", "odometry_topic": "odom", "reliability": "reliable"}


def truth(i: int) -> np.ndarray:
    return from_xyz_rpy(2.0 * i, 0.0, 1.7, 0.0, 0.0, 0.0)


def test_a_cheap_request_and_scans_go_on_while_a_verification_is_frozen_in_its_worker(ros_context):
    world = street_scene(seed=3)
    with running_registrar(ros_context, PARAMETERS) as harness:
        node = harness.node
        for i in range(3):
            harness.send_scan(scan(world, truth(i), 30.0, seed=i), 10.0 + i, T_odom_base=truth(i))
        assert wait_for(lambda: node.pipeline.keyframes.next_id == 3), node.summary()
        first = harness.call(harness.register_keyframes, RegisterKeyframes.Request(source_id=2, target_id=1))
        assert first.success and first.message.startswith("accepted"), first.message
        worker = node.verification_worker.pid
        assert worker is not None and worker != os.getpid()  # FPFH and ICP ran in the worker process

        os.kill(worker, signal.SIGSTOP)
        try:
            frozen = harness.register_keyframes.call_async(RegisterKeyframes.Request(source_id=2, target_id=0))
            assert wait_for(node.service_handlers.busy)  # that verification is in progress
            cheap = harness.call(harness.register_keyframes, RegisterKeyframes.Request(source_id=99, target_id=0))
            assert not cheap.success and cheap.message.startswith("unknown keyframe id 99"), cheap.message
            harness.send_scan(scan(world, truth(3), 30.0, seed=3), 13.0, T_odom_base=truth(3))
            assert wait_for(lambda: node.pipeline.keyframes.next_id == 4), node.summary()
            assert not frozen.done(), "the verification ended while its worker was stopped"
        finally:
            os.kill(worker, signal.SIGCONT)
        assert wait_for(frozen.done, 120) and frozen.result().success, frozen.result().message


def test_predator_encodes_and_registers_in_the_niced_worker_as_it_does_in_process():
    """The node's PREDATOR verification runs in its worker process: each keyframe's encoding comes back to be
    cached, two cached encodings go there to be registered, and the result is the in-process one."""
    source, target, _ = scan_pair(seed=4)
    worker = RegistrationWorker("predator", "", "cpu", "registrar-verify", niceness=5)
    try:
        encoded = worker.encode(source), worker.encode(target)
        assert worker.pid != os.getpid() and os.getpriority(os.PRIO_PROCESS, worker.pid) >= 5
        there = worker.register_encoded(*encoded)
        here = build("predator").register_encoded(*encoded)  # the child's encodings are valid here too
        assert np.array_equal(there.correspondences, here.correspondences)
        assert np.allclose(there.T_target_source, here.T_target_source, rtol=0, atol=1e-9)
        assert there.num_inliers > 50
        with pytest.raises(ValueError, match="points"):  # the registration's own error, through the pipe
            worker.encode(source[:5])
    finally:
        worker.close()
