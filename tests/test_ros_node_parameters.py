"""The registrar's parameters: invalid values stop the start with the reason, runtime changes are
validated (range, choices, cross-checks, read-only) and applied, and the shipped params file and the
README table are what the node declares."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from rclpy.parameter import Parameter
from ros_node_harness import running_registrar

from predator_ros.mapping.config import AcceptanceConfig
from predator_ros.node_settings import registrar_specs
from predator_ros.ros.registrar_node import RegistrarNode

ROOT = Path(__file__).resolve().parents[1]
FPFH = {"verification.method": "fpfh_ransac", "reliability": "reliable"}


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"keyframe.distance": -1.0}, "parameter keyframe.distance (New keyframe when the base moved"),
        ({"keyframe.distance": 2}, "parameter keyframe.distance"),  # an integer for a float
        ({"loop.max_candidates": 1000}, "out of range"),
        (
            {"queue.drop_policy": "drop_random"},
            "queue.drop_policy: 'drop_random' is not one of drop_oldest, drop_newest, drop_crowded",
        ),
        ({"reliability": "sometimes"}, "reliability: 'sometimes' is not one of best_effort, reliable"),
        ({"verification.method": "magic"}, "verification.method: 'magic' is not one of predator, fpfh_ransac"),
        ({"keyframe.max_encodings": 3000}, "need max_encodings (3000) <= max_clouds (2000)"),
        ({"loop.max_search_radius": 10.0}, "need search_radius (25.0) <= max_search_radius (10.0)"),
        (
            {"verification.method": "predator", "verification.device": "garbage"},
            "verification.device 'garbage' cannot be used here: Expected one of cpu, cuda",
        ),
        (  # no such GPU, or no CUDA at all
            {"verification.method": "predator", "verification.device": "cuda:99"},
            "verification.device 'cuda:99' cannot be used here",
        ),
    ],
)
def test_invalid_parameters_stop_the_start_with_the_reason(ros_context, overrides, message):
    with pytest.raises(ValueError) as error:
        RegistrarNode(
            context=ros_context,
            parameter_overrides=[Parameter(name, value=value) for name, value in {**FPFH, **overrides}.items()],
        )
    assert message in str(error.value)


def test_missing_predator_weights_stop_the_start_with_a_hint(ros_context, tmp_path):
    with pytest.raises(ValueError) as error:
        RegistrarNode(
            context=ros_context,
            parameter_overrides=[Parameter("verification.weights", value=str(tmp_path / "none.pt"))],
        )
    assert "PREDATOR weights not found" in str(error.value)
    assert "-p verification.method:=fpfh_ransac" in str(error.value)


def test_runtime_changes_are_validated_and_applied(ros_context):
    with running_registrar(ros_context, FPFH) as harness:
        node = harness.node
        rejected = {
            "loop.search_radius": (2000.0, "out of range"),
            "queue.drop_policy": ("sometimes", "is not one of drop_oldest, drop_newest, drop_crowded"),
            "keyframe.max_clouds": (100, "need max_encodings (200) <= max_clouds (100)"),
            "loop.max_search_radius": (20.0, "need search_radius (25.0) <= max_search_radius (20.0)"),
            "pose_graph.enabled": (False, "read-only"),
            "verification.method": ("icp", "read-only"),
        }
        for name, (value, reason) in rejected.items():
            (result,) = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and reason in result.reason, (name, result.reason)
        assert node.pipeline.config.loop.search_radius == 25.0
        results = node.set_parameters(
            [Parameter("loop.search_radius", value=40.0), Parameter("acceptance.min_inliers", value=50)]
        )
        assert all(r.successful for r in results)
        assert node.pipeline.config.loop.search_radius == 40.0 and node.pipeline.config.acceptance.min_inliers == 50
        assert node.get_parameter("loop.search_radius").value == 40.0


def test_icp_verifies_alone_and_a_global_method_gets_icp_as_its_second_hypothesis(ros_context):
    with running_registrar(ros_context, {**FPFH, "verification.method": "icp"}) as harness:
        assert harness.node.pipeline.prior_verifier is None  # ICP is itself the from-prior hypothesis
        assert harness.node.pipeline.config.acceptance == AcceptanceConfig()  # one acceptance for every method
    with running_registrar(ros_context, FPFH) as harness:
        assert harness.node.pipeline.prior_verifier is not None


def test_params_file_holds_every_parameter_at_its_default_and_loads(ros_context):
    path = ROOT / "config" / "registrar.yaml"
    values = yaml.safe_load(path.read_text())["registrar"]["ros__parameters"]
    assert values == {spec.name: spec.default for spec in registrar_specs()}
    node = RegistrarNode(
        context=ros_context,
        cli_args=["--ros-args", "--params-file", str(path), "-p", "verification.method:=fpfh_ransac"],
    )
    try:
        assert node.get_parameter("keyframe.distance").value == 1.5
        assert node.get_parameter("verification.method").value == "fpfh_ransac"
    finally:
        node.destroy_node()


def test_every_parameter_is_declared_with_a_description_and_its_range(ros_context):
    node = RegistrarNode(
        context=ros_context, parameter_overrides=[Parameter("verification.method", value="fpfh_ransac")]
    )
    try:
        for spec in registrar_specs():
            descriptor = node.describe_parameter(spec.name)
            assert descriptor.description == spec.description
            ranges = descriptor.floating_point_range or descriptor.integer_range
            assert (spec.range is None) == (not ranges), spec.name
            if ranges:
                assert (ranges[0].from_value, ranges[0].to_value) == spec.range
    finally:
        node.destroy_node()
