"""The shipped viewer configs (config/registrar.rviz, config/foxglove_layout.json) show only topics the
node and the replay's output bag carry, each with a display for its message type, and are installed."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from predator_ros.messages.topics import OUTPUT_TYPES, topic_name
from predator_ros.share import SHARE

CONFIG = Path(__file__).resolve().parents[1] / "config"
PUBLISHED = {topic_name(name): msgtype for name, msgtype in OUTPUT_TYPES.items()}
RVIZ_DISPLAY_TYPES = {
    "rviz_default_plugins/PointCloud2": "sensor_msgs/msg/PointCloud2",
    "rviz_default_plugins/MarkerArray": "visualization_msgs/msg/MarkerArray",
    "rviz_default_plugins/Path": "nav_msgs/msg/Path",
    "rviz_default_plugins/PoseArray": "geometry_msgs/msg/PoseArray",
}


def rviz_displays() -> list[dict]:
    config = yaml.safe_load((CONFIG / "registrar.rviz").read_text())
    return config["Visualization Manager"]["Displays"]


def foxglove_topics() -> set[str]:
    """Every topic the layout names: the 3D panels' topic settings and the message paths of other panels."""
    panels = json.loads((CONFIG / "foxglove_layout.json").read_text())["configById"]
    topics = set()
    for panel in panels.values():
        topics.update(panel.get("topics", {}))
        if "topicPath" in panel:
            topics.add(panel["topicPath"].split(".")[0])  # "/registrar/stats.data": topic, then field
    return topics


def test_every_rviz_topic_is_published_with_the_type_its_display_shows():
    shown = {display["Topic"]["Value"]: display["Class"] for display in rviz_displays() if "Topic" in display}
    assert {"/registrar/overlap_cloud", "/registrar/loop_markers", "/registrar/path"} <= set(shown)
    for topic, display in shown.items():
        assert topic in PUBLISHED, f"registrar.rviz shows {topic}, which nothing publishes"
        assert PUBLISHED[topic] == RVIZ_DISPLAY_TYPES[display], f"{display} cannot show {PUBLISHED[topic]}"


def test_the_rviz_point_cloud_displays_colour_by_fields_the_overlap_cloud_has():
    from predator_ros.messages.display import OVERLAP_FIELDS

    channels = {
        display["Channel Name"] for display in rviz_displays() if display["Class"] == "rviz_default_plugins/PointCloud2"
    }
    assert channels == {"overlap", "cloud"} and channels <= set(OVERLAP_FIELDS)


def test_every_foxglove_topic_is_published():
    topics = foxglove_topics()
    assert {
        "/registrar/overlap_cloud",
        "/registrar/loop_markers",
        "/registrar/path",
        "/registrar/loop_closures",
    } <= topics
    assert topics <= set(PUBLISHED), f"the layout names unpublished topics: {sorted(topics - set(PUBLISHED))}"


def test_the_viewer_configs_are_installed_with_the_package():
    for name in ("registrar.rviz", "foxglove_layout.json"):
        assert (SHARE / "config" / name).read_text() == (CONFIG / name).read_text(), (
            f"installed config/{name} is missing or stale: run make setup"
        )
