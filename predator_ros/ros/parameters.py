"""The registrar's ROS parameters: every setting of predator_ros/node_settings.py declared on the node with
the description, range and read-only flag of its config model, checked at start and whenever set.

rclpy enforces types, ranges (ParameterDescriptor ranges) and read-only flags itself; the checks a
descriptor cannot express (choices, max_encodings <= max_clouds <= max_count, ...) come from
building the NodeSettings and MappingConfig the values would give (node_settings.problems).
"""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.qos import ReliabilityPolicy

from predator_ros.config import ParameterSpec
from predator_ros.mapping import MappingConfig
from predator_ros.node_settings import mapping_config, problems, read_only, registrar_specs, settings_of

RELIABILITY_POLICIES = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    result = ParameterDescriptor(description=spec.description, read_only=read_only(spec.name))
    if spec.range is not None and spec.type is int:
        result.integer_range = [IntegerRange(from_value=spec.range[0], to_value=spec.range[1], step=1)]
    elif spec.range is not None:
        result.floating_point_range = [
            FloatingPointRange(from_value=float(spec.range[0]), to_value=float(spec.range[1]), step=0.0)
        ]
    if spec.choices is not None:
        result.additional_constraints = "one of: " + ", ".join(spec.choices)
    return result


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
        self.settings = settings_of(self.values)  # read per published message: validated once per change
        self._on_change = on_change
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._apply)

    def mapping_config(self) -> MappingConfig:
        return mapping_config(self.values)

    def _check(self, parameters) -> SetParametersResult:
        problem = problems({**self.values, **{p.name: p.value for p in parameters}})
        return SetParametersResult(successful=problem is None, reason=problem or "")

    def _apply(self, parameters) -> None:
        self.values.update({p.name: p.value for p in parameters})
        self.settings = settings_of(self.values)
        self._on_change({p.name for p in parameters})
