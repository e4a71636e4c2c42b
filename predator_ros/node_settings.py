"""The registrar's settings without ROS: the node's own (NodeSettings) plus the mapping core's
(MappingConfig), as ParameterSpecs with descriptions and ranges. The node declares them as ROS
parameters (predator_ros/ros/parameters.py); the replay takes its output periods from the same
defaults; the README table and config/registrar.yaml are generated from them (parameter_table.py).

`odometry.source` is not a parameter: it follows `odometry_topic` (empty: KISS-ICP). pose_graph.*,
odometry.*, relocalization.* (and most node parameters) are read-only: they shape objects made at
startup.
"""

from __future__ import annotations

from typing import Literal, Self

from pydantic import ConfigDict, Field, model_validator

from predator_ros.config import ConfigError, ConfigModel, ParameterSpec, parameter_specs
from predator_ros.mapping import MappingConfig, with_updates
from predator_ros.registration import METHODS

RELIABILITY = ("best_effort", "reliable")


class NodeSettings(ConfigModel):
    """The node's own parameters: Python names, with the ROS names (verification.*) as aliases."""

    model_config = ConfigDict(validate_by_name=True)

    reliability: Literal[RELIABILITY] = Field(
        "best_effort",
        description=(
            "QoS reliability of the points and odometry subscriptions: 'best_effort' (sensor-data QoS, matches any "
            "publisher) or 'reliable' (no drops of big clouds, needs a reliable publisher)"
        ),
    )
    depth: int = Field(10, ge=1, le=1000, description="QoS history depth of the points subscription")
    odometry_topic: str = Field(
        "",
        description=(
            "nav_msgs/Odometry topic with the pose of the cloud frame in odom_frame; empty: odometry from the clouds "
            "themselves (KISS-ICP)"
        ),
    )
    map_frame: str = Field(
        "map", description=("Frame of the loop-corrected outputs (~/path, ~/keyframes, ~/loop_markers)")
    )
    odom_frame: str = Field("odom", description=("Frame of the odometry; map_frame -> odom_frame is published on /tf"))
    base_frame: str = Field("", description="Frame of the scans; empty: the frame_id of the incoming clouds")
    publish_tf: bool = Field(True, description="Publish the map_frame -> odom_frame correction on /tf")
    transform_tolerance: float = Field(
        0.2,
        ge=0.0,
        le=10.0,
        description=("map -> odom is stamped this long after each scan, so TF lookups succeed until the next one (s)"),
    )
    save_directory: str = Field(
        "~/.ros/predator_ros/keyframes", description=("Where ~/save_keyframes writes keyframes, poses and loop edges")
    )
    load_directory: str = Field("", description=("Start from a state written by ~/save_keyframes; empty: start empty"))
    prior_map: str = Field(
        "",
        description=(
            "A saved map (~/save_keyframes, replay_bag --save-map) to load as session 0; this drive becomes a new "
            "session in its own odometry frame, merged into it by place-recognition loops; empty: none"
        ),
    )
    report_period_s: float = Field(
        5.0, ge=0.1, le=3600.0, description=("Seconds between progress lines in the log and ~/stats messages")
    )
    publish_period_s: float = Field(
        1.0, ge=0.05, le=3600.0, description=("Seconds between ~/path and ~/keyframes updates (when changed)")
    )
    method: Literal[tuple(METHODS)] = Field(
        "predator",
        alias="verification.method",
        description=("Loop verification: 'predator', 'fpfh_ransac', or 'icp' / 'gicp' alone from the odometry guess"),
    )
    weights: str = Field(
        "",
        alias="verification.weights",
        description=("PREDATOR checkpoint; empty: the shipped predator_ros/weights file"),
    )
    niceness: int = Field(
        10,
        ge=0,
        le=19,
        alias="verification.niceness",
        description=(
            "How far loop verification (its thread and its child process, where the registrations run) yields the CPU "
            "to the scan path (decoding, KISS-ICP): the nice value it adds to its own. 0: the same priority"
        ),
    )
    torch_threads: int = Field(
        1,
        ge=0,
        le=1024,
        alias="verification.threads",
        description=(
            "Torch threads of PREDATOR's network in the verification's process; 0: one per core. 1 leaves the other "
            "cores to the odometry, at about a second per keyframe's encoding on 64 beams"
        ),
    )
    yield_backlog: int = Field(
        2,
        ge=0,
        le=1000,
        alias="verification.yield_backlog",
        description=(
            "Loop verification starts no new work while more than this many clouds wait for the odometry or for the "
            "mapping, neither a new pair nor the registration of a pair it has encoded: on a machine too slow for "
            "both, the odometry keeps the sensor's rate and candidates wait in the queue (dropped beyond queue.size, "
            "counted), not clouds. scan.backlog or more: verification never waits"
        ),
    )
    device: str = Field(
        "cpu",
        alias="verification.device",
        description=(
            "Torch device of the PREDATOR network, e.g. 'cpu', 'cuda' or 'cuda:1' (only 'predator' uses it); one torch "
            "cannot use here stops the start with the reason"
        ),
    )

    @model_validator(mode="after")
    def _one_start_map(self) -> Self:
        if self.load_directory and self.prior_map:
            raise ValueError(
                "load_directory (continue a saved map) and prior_map (add a session to one) exclude each other"
            )
        return self


NODE_SPECS = parameter_specs(NodeSettings())
NODE_NAMES = {spec.name for spec in NODE_SPECS}
RUNTIME_NODE_PARAMETERS = {"publish_tf", "transform_tolerance", "save_directory"}
RESTART_SECTIONS = ("pose_graph.", "odometry.", "relocalization.")
DERIVED = {"odometry.source", "odometry.kiss_icp_process"}


def registrar_specs() -> list[ParameterSpec]:
    """Every parameter of the node, in declaration order (the README table is generated from this)."""
    return NODE_SPECS + [spec for spec in parameter_specs(MappingConfig()) if spec.name not in DERIVED]


def read_only(name: str) -> bool:
    if name in NODE_NAMES:
        return name not in RUNTIME_NODE_PARAMETERS
    return name.startswith(RESTART_SECTIONS)


def settings_of(values: dict) -> NodeSettings:
    """The validated NodeSettings of a full set of parameter values; raises ConfigError."""
    return NodeSettings.from_dict({name: values[name] for name in NODE_NAMES})


def mapping_config(values: dict) -> MappingConfig:
    """The validated MappingConfig of a full set of parameter values; raises ConfigError."""
    updates = {name: value for name, value in values.items() if name not in NODE_NAMES}
    updates["odometry.source"] = "topic" if values["odometry_topic"] else "kiss_icp"
    updates["odometry.kiss_icp_process"] = True  # services and the verifier keep running during its calls
    return with_updates(MappingConfig(), updates)


def problems(values: dict) -> str | None:
    """Why these values cannot run, on one line ("parameter reliability: 'x' is not one of ..."), or None."""
    try:
        settings_of(values)
        mapping_config(values)
    except ConfigError as error:
        return "; ".join(f"parameter {problem}" for problem in error.problems) if error.problems else str(error)
    return None
