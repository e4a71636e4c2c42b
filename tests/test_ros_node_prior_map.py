"""The node's prior_map parameter over loopback DDS: a saved map is loaded as session 0 and the node's own
drive starts a new session in its own odometry frame; ~/stats reports the sessions; load_directory and
prior_map together stop the start."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_node_harness import running_registrar, wait_for

from predator_ros.data.synthetic import plan_drive
from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.mapping import LoopClosurePipeline, MappingConfig
from predator_ros.ros.registrar_node import RegistrarNode

FPFH = {"verification.method": "fpfh_ransac", "reliability": "reliable"}
NEW_ODOM = from_xyz_rpy(-40.0, 25.0, 0.0, 0.0, 0.0, np.radians(70))  # the new drive's odometry frame in the map


def never_verified(source, target, init):
    raise AssertionError("the saved map is only built here")


@pytest.fixture(scope="module")
def drive():
    return plan_drive(11, 12, "grid", 16, 1.5)


@pytest.fixture(scope="module")
def saved_map(drive, tmp_path_factory):
    pipeline = LoopClosurePipeline(MappingConfig(), never_verified)
    for i in range(0, 12, 3):
        pipeline.process_scan(float(drive.times[i]), drive.scan(i)[:, :3], drive.poses[i])
    return pipeline.save(tmp_path_factory.mktemp("map")), pipeline.keyframes.next_id


def test_a_node_with_prior_map_drives_a_new_session_and_reports_the_sessions(ros_context, drive, saved_map):
    directory, mapped = saved_map
    assert mapped >= 2
    parameters = {**FPFH, "prior_map": str(directory), "odometry_topic": "odom", "report_period_s": 0.2}
    with running_registrar(ros_context, parameters) as harness:
        assert wait_for(lambda: harness.received["stats"])
        assert json.loads(harness.received["stats"][-1].data)["node"]["sessions"] == [0, mapped]
        harness.send_scan(drive.scan(6)[:, :3], 500.0, T_odom_base=NEW_ODOM @ drive.poses[6], timeout_s=60)
        pipeline = harness.node.pipeline
        assert wait_for(lambda: pipeline.keyframes.next_id == mapped + 1, 30), harness.node.summary()
        assert pipeline.session_of(mapped) == 1 and pipeline.session_of(mapped - 1) == 0
        assert pipeline.session_T_map_odom(1) is None  # free until an inter-session loop ties the sessions


def test_load_directory_and_prior_map_together_stop_the_start(ros_context, saved_map):
    directory, _ = saved_map
    with pytest.raises(ValueError) as error:
        RegistrarNode(
            context=ros_context,
            parameter_overrides=[
                Parameter(name, value=value)
                for name, value in {**FPFH, "prior_map": str(directory), "load_directory": str(directory)}.items()
            ],
        )
    assert "load_directory (continue a saved map) and prior_map (add a session to one) exclude each other" in str(
        error.value
    )
