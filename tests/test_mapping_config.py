"""Mapping config: ranges and choices enforced with messages naming the field; YAML round trip."""

import pytest

from predator_ros.mapping.config import ConfigError, KeyframeConfig, MappingConfig, parameter_specs, with_updates
from predator_ros.mapping.keyframe_map import KeyframeMap


def test_defaults_are_valid_and_every_field_is_described():
    specs = parameter_specs()
    names = {spec.name for spec in specs}
    assert {
        "keyframe.distance",
        "loop.search_radius",
        "acceptance.min_inlier_ratio",
        "pose_graph.robust_kernel",
        "odometry.source",
        "queue.drop_policy",
    } <= names
    for spec in specs:
        assert spec.description, spec.name
        assert isinstance(spec.default, spec.type), spec.name
        if spec.type in (int, float):
            assert spec.range is not None and spec.range[0] <= spec.default <= spec.range[1], spec.name


@pytest.mark.parametrize(
    "updates, message",
    [
        ({"keyframe.distance": 0.0}, "keyframe.distance: 0.0 is outside [0.05, 100.0]"),
        ({"loop.max_candidates": 0}, "loop.max_candidates: 0 is outside [1, 100]"),
        ({"acceptance.min_inlier_ratio": 1.5}, "acceptance.min_inlier_ratio: 1.5 is outside"),
        ({"loop.max_candidates": 2.5}, "loop.max_candidates: expected int, got 2.5"),
        ({"pose_graph.enabled": "yes"}, "pose_graph.enabled: expected bool"),
        ({"odometry.source": "gps"}, "odometry.source: 'gps' is not one of topic, kiss_icp"),
        ({"keyframe.max_encodings": 3000}, "max_encodings (3000) <= max_clouds (2000)"),
        ({"loop.radius": 3.0}, "unknown key loop.radius"),
        ({"frames.map": "map"}, "unknown config section 'frames'"),
    ],
)
def test_bad_values_are_rejected_with_the_field_named(updates, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        with_updates(MappingConfig(), updates)


def test_all_problems_are_reported_at_once():
    with pytest.raises(ConfigError) as error:
        with_updates(MappingConfig(), {"keyframe.distance": -1.0, "queue.size": 0})
    assert "keyframe.distance" in str(error.value) and "queue.size" in str(error.value)


def test_yaml_round_trip_and_int_for_float(tmp_path):
    config = with_updates(MappingConfig(), {"loop.search_radius": 30, "pose_graph.robust_kernel": "huber"})
    assert config.loop.search_radius == 30.0 and isinstance(config.loop.search_radius, float)
    config.to_yaml(tmp_path / "mapping.yaml")
    assert MappingConfig.from_yaml(tmp_path / "mapping.yaml") == config
    assert MappingConfig.from_dict(None) == MappingConfig() == MappingConfig.from_dict({"loop": None})


def test_sections_are_validated_when_built_and_immutable():
    with pytest.raises(ConfigError, match=r"max_encodings \(3\) <= max_clouds \(2\)"):
        KeyframeConfig(max_encodings=3, max_clouds=2)
    config = MappingConfig()
    with pytest.raises(ValueError, match="frozen"):
        config.keyframe.distance = 2.0
    changed = config.keyframe.replace(distance=2.0)
    assert changed.distance == 2.0 and config.keyframe.distance == 1.5
    with pytest.raises(ConfigError, match="keyframe.distance|distance: -2.0 is outside"):
        config.keyframe.replace(distance=-2.0)


@pytest.mark.parametrize(
    "source, edges, measured",
    [
        ("topic", "auto", True),
        ("kiss_icp", "auto", False),  # KISS-ICP is scan-to-map ICP already
        ("kiss_icp", "icp", True),
        ("topic", "odometry", False),
    ],
)
def test_odometry_edges_auto_measures_by_icp_unless_the_odometry_is_kiss_icps(source, edges, measured):
    config = with_updates(MappingConfig(), {"odometry.source": source, "pose_graph.odometry_edges": edges})
    assert config.icp_edges is measured
    assert (KeyframeMap(config).edges is not None) is measured
