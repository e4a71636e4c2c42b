"""The registrar's output topics, shared by the node's publishers and the replay's output bag.

Private topics live under the node name (e.g. /registrar/loop_closures); "tf" is the global /tf.
Latched ones are transient-local with depth 1, so a viewer started later still gets the latest.
"""

from __future__ import annotations

from predator_ros.messages.build import LOOP_CLOSURE

OUTPUT_TYPES = {
    "loop_closures": LOOP_CLOSURE,
    "overlap_cloud": "sensor_msgs/msg/PointCloud2",
    "loop_markers": "visualization_msgs/msg/MarkerArray",
    "keyframes": "geometry_msgs/msg/PoseArray",
    "path": "nav_msgs/msg/Path",
    "stats": "std_msgs/msg/String",
    "tf": "tf2_msgs/msg/TFMessage",
}
LATCHED = ("loop_markers", "keyframes", "path")
DEPTHS = {"loop_closures": 100, "overlap_cloud": 5, "stats": 10, "tf": 100}  # latched topics: 1


def topic_name(name: str, node_name: str = "registrar") -> str:
    """Full topic of output `name` for a node called `node_name`."""
    return "/tf" if name == "tf" else f"/{node_name.strip('/')}/{name}"
