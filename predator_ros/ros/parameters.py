"""Parameters of the registrar: the node's own plus the mapping core's, declared with descriptions and
ranges, checked at start and whenever they are set.

rclpy enforces types, ranges (ParameterDescriptor ranges) and read-only flags itself; this module
adds the checks a descriptor cannot express (choices, max_encodings <= max_clouds <= max_count, ...)
by building the MappingConfig the values would give. `odometry.source` is not a parameter: it
follows `odometry_topic` (empty: KISS-ICP). pose_graph.*, odometry.*, relocalization.* (and most node parameters)
are read-only: they shape objects made at startup.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException

from predator_ros.mapping import ConfigError, MappingConfig, ParameterSpec, parameter_specs, with_updates
from predator_ros.mapping.verifiers import METHODS

RELIABILITY = ("best_effort", "reliable")


def _spec(name, default, description, range=None, choices=None) -> ParameterSpec:
    return ParameterSpec(name, default, type(default), range, choices, description)


NODE_SPECS = [
    _spec("reliability", "best_effort", "QoS reliability of the points and odometry subscriptions: 'best_effort' "
          "(sensor-data QoS, matches any publisher) or 'reliable' (no drops of big clouds, needs a reliable "
          "publisher)", choices=RELIABILITY),
    _spec("depth", 10, "QoS history depth of the points subscription", (1, 1000)),
    _spec("odometry_topic", "", "nav_msgs/Odometry topic with the pose of the cloud frame in odom_frame; "
          "empty: odometry from the clouds themselves (KISS-ICP)"),
    _spec("map_frame", "map", "Frame of the loop-corrected outputs (~/path, ~/keyframes, ~/loop_markers)"),
    _spec("odom_frame", "odom", "Frame of the odometry; map_frame -> odom_frame is published on /tf"),
    _spec("base_frame", "", "Frame of the scans; empty: the frame_id of the incoming clouds"),
    _spec("publish_tf", True, "Publish the map_frame -> odom_frame correction on /tf"),
    _spec("transform_tolerance", 0.2, "map -> odom is stamped this long after each scan, so TF lookups "
          "succeed until the next one (s)", (0.0, 10.0)),
    _spec("save_directory", "~/.ros/predator_ros/keyframes", "Where ~/save_keyframes writes keyframes, poses "
          "and loop edges"),
    _spec("load_directory", "", "Start from a state written by ~/save_keyframes; empty: start empty"),
    _spec("report_period_s", 5.0, "Seconds between progress lines in the log and ~/stats messages", (0.1, 3600.0)),
    _spec("publish_period_s", 1.0, "Seconds between ~/path and ~/keyframes updates (when changed)", (0.05, 3600.0)),
    _spec("verification.method", "predator", "Loop verification: 'predator', 'fpfh_ransac', or 'icp' / 'gicp' "
          "alone from the odometry guess", choices=METHODS),
    _spec("verification.weights", "", "PREDATOR checkpoint; empty: the shipped predator_ros/weights file"),
    _spec("verification.device", "cpu", "Torch device of the PREDATOR network, e.g. 'cpu' or 'cuda'"),
]
NODE_NAMES = {spec.name for spec in NODE_SPECS}
RUNTIME_NODE_PARAMETERS = {"publish_tf", "transform_tolerance", "save_directory"}
RESTART_SECTIONS = ("pose_graph.", "odometry.", "relocalization.")
DERIVED = {"odometry.source", "odometry.kiss_icp_process"}


@dataclass(frozen=True)
class NodeSettings:
    """Typed view of the node's own parameters (verification.* without its prefix)."""

    reliability: str
    depth: int
    odometry_topic: str
    map_frame: str
    odom_frame: str
    base_frame: str
    publish_tf: bool
    transform_tolerance: float
    method: str
    weights: str
    device: str
    save_directory: str
    load_directory: str
    report_period_s: float
    publish_period_s: float


def registrar_specs() -> list[ParameterSpec]:
    """Every parameter of the node, in declaration order (the README table is generated from this)."""
    return NODE_SPECS + [spec for spec in parameter_specs() if spec.name not in DERIVED]


def read_only(name: str) -> bool:
    if name in NODE_NAMES:
        return name not in RUNTIME_NODE_PARAMETERS
    return name.startswith(RESTART_SECTIONS)


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    result = ParameterDescriptor(description=spec.description, read_only=read_only(spec.name))
    if spec.range is not None and spec.type is int:
        result.integer_range = [IntegerRange(from_value=spec.range[0], to_value=spec.range[1], step=1)]
    elif spec.range is not None:
        result.floating_point_range = [FloatingPointRange(from_value=float(spec.range[0]),
                                                          to_value=float(spec.range[1]), step=0.0)]
    if spec.choices is not None:
        result.additional_constraints = "one of: " + ", ".join(spec.choices)
    return result


def settings_of(values: dict) -> NodeSettings:
    return NodeSettings(**{f.name: values[_node_name(f.name)] for f in fields(NodeSettings)})


def _node_name(field_name: str) -> str:
    return f"verification.{field_name}" if field_name in ("method", "weights", "device") else field_name


def mapping_config(values: dict) -> MappingConfig:
    """The validated MappingConfig of a full set of parameter values; raises ConfigError."""
    updates = {name: value for name, value in values.items() if name not in NODE_NAMES}
    updates["odometry.source"] = "topic" if values["odometry_topic"] else "kiss_icp"
    updates["odometry.kiss_icp_process"] = True  # services and the verifier keep running during its calls
    return with_updates(MappingConfig(), updates)


def problems(values: dict) -> str | None:
    """Why these values cannot run, or None."""
    for spec in NODE_SPECS:
        if spec.choices is not None and values[spec.name] not in spec.choices:
            return f"parameter {spec.name} must be one of {', '.join(spec.choices)}, got {values[spec.name]!r}"
    try:
        mapping_config(values)
    except ConfigError as error:
        return str(error)
    return None


class RegistrarParameters:
    """Declares every parameter on `node` and keeps `values` in step with accepted changes.

    Construction raises ValueError for values that cannot run; later changes are rejected with the
    reason (rclpy reports it to the caller of set_parameters) and accepted ones reach `on_change`.
    """

    def __init__(self, node, on_change):
        specs = registrar_specs()
        for spec in specs:
            try:
                node.declare_parameter(spec.name, spec.type(spec.default), descriptor(spec))
            except ParameterException as error:  # a wrong type or out of range in the overrides
                raise ValueError(f"parameter {spec.name} ({spec.description}): {error}") from None
        self.values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
        problem = problems(self.values)
        if problem:
            raise ValueError(problem)
        self._on_change = on_change
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._apply)

    @property
    def settings(self) -> NodeSettings:
        return settings_of(self.values)

    def mapping_config(self) -> MappingConfig:
        return mapping_config(self.values)

    def _check(self, parameters) -> SetParametersResult:
        problem = problems({**self.values, **{p.name: p.value for p in parameters}})
        return SetParametersResult(successful=problem is None, reason=problem or "")

    def _apply(self, parameters) -> None:
        self.values.update({p.name: p.value for p in parameters})
        self._on_change({p.name for p in parameters})
