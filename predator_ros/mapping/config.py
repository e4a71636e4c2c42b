"""Typed configuration of the mapping core, with ranges and descriptions on every field.

Each field carries machine-readable metadata (description, inclusive range or choices), so the ROS
node can declare its parameters from `parameter_specs()` and both node and replay share one
`validate()`. Sections follow the pipeline: keyframe -> loop -> acceptance -> pose_graph, plus the
odometry front end, the verification queue and the scan input checks. Frames are a node concern and live there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple


def param(default, description: str, range: tuple | None = None, choices: tuple | None = None):
    """A dataclass field with its description and its valid range (inclusive) or choices."""
    return field(default=default, metadata={"description": description, "range": range, "choices": choices})


@dataclass
class KeyframeConfig:
    distance: float = param(1.5, "New keyframe when the base moved this far since the last one (m)", (0.05, 100.0))
    angle_deg: float = param(15.0, "New keyframe when the base turned this much since the last one (deg)",
                             (0.5, 180.0))
    voxel_size: float = param(0.3, "Voxel size of the stored keyframe cloud (m)", (0.01, 5.0))
    max_count: int = param(5000, "Keyframes kept at all; the oldest are dropped beyond (poses stay in the graph)",
                           (2, 10_000_000))
    max_clouds: int = param(2000, "Keyframes keeping their cloud; the oldest clouds are dropped beyond",
                            (2, 10_000_000))
    max_encodings: int = param(200, "Keyframes keeping a cached PREDATOR encoding; the oldest are dropped beyond",
                               (1, 10_000_000))


@dataclass
class LoopConfig:
    search_radius: float = param(25.0, "Candidates lie within this distance of the new keyframe (m); wider than "
                                 "ICP tools use since PREDATOR registers low-overlap pairs", (0.5, 1000.0))
    search_radius_growth: float = param(0.05, "The radius grows by this per metre driven between the two keyframes "
                                        "since the last accepted loop: room for odometry drift (m/m)", (0.0, 1.0))
    max_search_radius: float = param(75.0, "Cap on the grown search radius (m)", (0.5, 1000.0))
    min_travel: float = param(50.0, "Candidates are at least this far back along the path (m)", (0.0, 1e6))
    min_time_gap: float = param(2.0, "Candidates are at least this much older than the new keyframe (s); "
                                "min_travel does the gating, this only guards against standing still", (0.0, 1e7))
    max_candidates: int = param(3, "Candidates per keyframe: the closest of each earlier pass, then the "
                                "next closest", (1, 100))
    min_interval: int = param(5, "No new loop search for this many keyframes after an accepted loop", (0, 100_000))
    place_recognition: str = param("scan_context", "Second candidate source, by appearance and with no position prior: "
                                   "'scan_context' (numpy), 'map_closures' (needs the map-closures package) "
                                   "or 'none' (radius search only)", choices=("none", "scan_context", "map_closures"))
    place_recognition_top_k: int = param(3, "Candidates per keyframe from place recognition, besides the radius "
                                         "search's", (1, 100))
    place_recognition_max_distance: float = param(0.3, "Place-recognition candidates need a descriptor distance "
                                                  "at most this (scan_context: 1 - column cosine; map_closures: "
                                                  "1 / ORB inliers)", (0.0, 1.0))
    place_recognition_local_map: int = param(3, "Keyframes stacked (by odometry) into each descriptor; a few "
                                             "fill the grid of a sparse 16-beam scan", (1, 100))


@dataclass
class AcceptanceConfig:
    """Evidence a loop needs (mapping/acceptance.py). Defaults calibrated on held-out pairs with hard
    negatives: `python launchless_scripts/calibrate_acceptance.py` (docs/BENCHMARKS.md#acceptance)."""

    min_overlap: float = param(0.1, "Min mean predicted overlap of each cloud (skipped when not predicted)",
                               (0.0, 1.0))
    min_inliers: int = param(25, "Prior-free estimate: min feature correspondences within agreement_distance of "
                             "the pose", (0, 10_000_000))
    min_inlier_ratio: float = param(0.03, "Prior-free estimate: min share of the correspondences that are inliers",
                                    (0.0, 1.0))
    min_overlap_agreement: float = param(0.3, "Prior-free estimate: min overlap-weighted share of each cloud's "
                                         "structure points (not ground) with a partner under the pose (skipped "
                                         "when overlap is not predicted)", (0.0, 1.0))
    min_prior_support: int = param(25, "From-prior estimate: min feature correspondences of the prior-free "
                                   "estimate within agreement_distance of its pose", (0, 10_000_000))
    min_prior_agreement: float = param(0.35, "From-prior estimate: min overlap agreement, as min_overlap_agreement",
                                       (0.0, 1.0))
    agreement_distance: float = param(0.6, "Distance for inliers and overlap agreement (m)", (0.01, 10.0))
    min_fitness: float = param(0.05, "Min share of source points with a target neighbour after refinement", (0.0, 1.0))
    max_rmse: float = param(0.5, "Max refinement RMSE of the neighbour distances (m)", (0.001, 100.0))
    prior_hypothesis: bool = param(True, "Also run ICP from the loop-corrected odometry prior; taken when the "
                                   "prior-free estimate fails and ICP stays within the drift tolerance")
    translation_drift: float = param(0.05, "From-prior estimate: odometry translation drift per metre travelled "
                                     "(m/m)", (0.0, 1.0))
    rotation_drift_deg: float = param(0.05, "From-prior estimate: odometry heading drift per metre travelled "
                                      "(deg/m)", (0.0, 10.0))
    min_translation_tolerance: float = param(1.0, "From-prior estimate: allowed deviation from odometry on short "
                                             "paths (m)", (0.0, 1000.0))
    min_rotation_tolerance_deg: float = param(5.0, "From-prior estimate: allowed rotation deviation on short "
                                              "paths (deg)", (0.0, 180.0))
    max_translation_tolerance: float = param(20.0, "From-prior estimate: cap on the allowed translation "
                                             "deviation (m)", (0.0, 10000.0))
    max_rotation_tolerance_deg: float = param(45.0, "From-prior estimate: cap on the allowed rotation "
                                              "deviation (deg)", (0.0, 180.0))


@dataclass
class PoseGraphConfig:
    enabled: bool = param(True, "Optimise a pose graph over odometry and loop edges (needs gtsam)")
    odometry_sigma_translation: float = param(0.05, "Std dev of an odometry edge translation (m)", (1e-6, 100.0))
    odometry_sigma_rotation_deg: float = param(0.5, "Std dev of an odometry edge rotation (deg)", (1e-6, 180.0))
    loop_sigma_translation: float = param(0.2, "Std dev of a loop edge translation (m)", (1e-6, 100.0))
    loop_sigma_rotation_deg: float = param(2.0, "Std dev of a loop edge rotation (deg)", (1e-6, 180.0))
    robust_kernel: str = param("gnc", "Loop-edge robustness: 'gnc' rejects loops inconsistent with odometry and "
                               "the other loops (reported as rejected); 'cauchy'/'huber' only bound their pull; "
                               "'none' only for diagnosis",
                               choices=("gnc", "cauchy", "huber", "none"))
    gnc_inlier_probability: float = param(0.9999, "GNC keeps a loop edge whose residual is below this chi-square "
                                          "quantile (6 dof) of the loop noise", (0.5, 0.999999))
    kernel_width: float = param(3.0, "Cauchy/Huber kernel width in loop-noise standard deviations",
                                (0.1, 100.0))
    optimize_every: int = param(1, "Optimise after this many accepted loops", (1, 100_000))
    max_iterations: int = param(100, "Levenberg-Marquardt iterations per optimisation", (1, 10_000))


@dataclass
class OdometryConfig:
    source: str = param("topic", "'topic': poses given with each scan or by add_odometry; 'kiss_icp': "
                        "internal LiDAR odometry", choices=("topic", "kiss_icp"))
    max_stamp_gap: float = param(0.5, "Max time between the two odometry poses a scan is interpolated from (s)",
                                 (0.001, 60.0))
    hold_time: float = param(2.0, "How long a scan waits for odometry before it is dropped (s); 2 s rides out "
                                 "a Fast DDS resend of a lost reliable sample", (0.0, 60.0))
    history: float = param(30.0, "Odometry history kept for matching (s)", (0.1, 3600.0))
    kiss_icp_max_range: float = param(100.0, "KISS-ICP: ignore points farther than this (m)", (1.0, 1000.0))
    kiss_icp_min_range: float = param(1.0, "KISS-ICP: ignore points closer than this, e.g. the vehicle (m)",
                                      (0.0, 100.0))
    kiss_icp_voxel_size: float = param(1.0, "KISS-ICP: voxel size of its local map (m)", (0.01, 10.0))
    kiss_icp_process: bool = param(False, "KISS-ICP in a child process, so its long calls (which hold Python's "
                                   "lock) never stall the other threads; the node always does this")


@dataclass
class QueueConfig:
    size: int = param(16, "Candidates waiting for verification at most", (1, 100_000))
    drop_policy: str = param("drop_oldest", "When full: 'drop_oldest' keeps the newest candidates (the robot is "
                             "there now), 'drop_newest' refuses new ones", choices=("drop_oldest", "drop_newest"))


@dataclass
class ScanConfig:
    max_points: int = param(300_000, "Point budget of a scan: bigger clouds are thinned evenly to this many points "
                            "before odometry (a 64-beam scan has about 120k)", (1000, 100_000_000))
    min_points: int = param(10, "Scans with fewer usable points are rejected", (1, 1_000_000))
    min_extent: float = param(1.0, "Scans whose points all fit in a box this small (longest side, m) are rejected "
                              "as degenerate, e.g. all points identical", (0.0, 1000.0))
    max_range: float = param(1000.0, "Points farther than this from the sensor are dropped as garbage (m)",
                             (1.0, 1e7))
    backlog: int = param(2, "Node: received scans waiting to be processed, at most; beyond, the oldest waiting "
                         "scan is shed (counted): under overload the newest are processed", (1, 1000))


@dataclass
class RelocalizationConfig:
    on_start: bool = param(False, "With load_directory: find the first scans in the loaded map (no prior) before "
                           "mapping on, so a restarted robot continues in the saved map frame")
    start_attempts: int = param(5, "Scans tried at start-up before giving up (then mapping goes on unrelocalized)",
                                (1, 1000))


@dataclass
class MappingConfig:
    keyframe: KeyframeConfig = field(default_factory=KeyframeConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    acceptance: AcceptanceConfig = field(default_factory=AcceptanceConfig)
    pose_graph: PoseGraphConfig = field(default_factory=PoseGraphConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    queue: QueueConfig = field(default_factory=QueueConfig)
    scan: ScanConfig = field(default_factory=ScanConfig)
    relocalization: RelocalizationConfig = field(default_factory=RelocalizationConfig)


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type or out of range; the message says which."""


class ParameterSpec(NamedTuple):
    name: str  # dotted, e.g. "keyframe.distance"
    default: Any
    type: type
    range: tuple | None
    choices: tuple | None
    description: str


def parameter_specs(config: MappingConfig | None = None) -> list[ParameterSpec]:
    """Every leaf field as (dotted name, value of `config` or the default, type, range, choices, description)."""
    config = config or MappingConfig()
    specs = []
    for section in dataclasses.fields(config):
        values = getattr(config, section.name)
        for f in dataclasses.fields(values):
            specs.append(ParameterSpec(f"{section.name}.{f.name}", getattr(values, f.name), _field_type(f),
                                       f.metadata["range"], f.metadata["choices"], f.metadata["description"]))
    return specs


def _field_type(f: dataclasses.Field) -> type:
    return {"float": float, "int": int, "bool": bool, "str": str}[f.type]


def validate(config: MappingConfig) -> MappingConfig:
    """Raise ConfigError listing every bad value; return the config unchanged when all are valid."""
    problems = [problem for spec in parameter_specs(config) if (problem := _check(spec))]
    k = config.keyframe
    if not k.max_encodings <= k.max_clouds <= k.max_count:
        problems.append(f"keyframe: need max_encodings ({k.max_encodings}) <= max_clouds ({k.max_clouds}) <= "
                        f"max_count ({k.max_count}), since encodings are evicted before clouds before keyframes")
    a = config.acceptance
    if a.min_translation_tolerance > a.max_translation_tolerance or \
            a.min_rotation_tolerance_deg > a.max_rotation_tolerance_deg:
        problems.append("acceptance: min_*_tolerance must not exceed max_*_tolerance")
    if problems:
        raise ConfigError("invalid mapping configuration:\n  " + "\n  ".join(problems))
    return config


def _check(spec: ParameterSpec) -> str | None:
    value = spec.default
    expected = (int, float) if spec.type is float else spec.type
    if isinstance(value, bool) and spec.type is not bool or not isinstance(value, expected):
        return f"{spec.name}: expected {spec.type.__name__}, got {value!r}"
    if spec.range is not None and not spec.range[0] <= value <= spec.range[1]:
        return f"{spec.name}: {value} is outside [{spec.range[0]}, {spec.range[1]}] ({spec.description})"
    if spec.choices is not None and value not in spec.choices:
        return f"{spec.name}: {value!r} is not one of {', '.join(spec.choices)}"
    return None


def config_from_dict(data: dict | None) -> MappingConfig:
    """Build and validate a config from nested sections; unknown sections or keys are errors."""
    config, data = MappingConfig(), data or {}
    sections = {f.name for f in dataclasses.fields(config)}
    for name, values in data.items():
        if name not in sections:
            raise ConfigError(f"unknown config section {name!r}; known: {', '.join(sorted(sections))}")
        if not isinstance(values, dict | None):
            raise ConfigError(f"config section {name!r} must be a mapping, got {values!r}")
        section = getattr(config, name)
        known = {f.name: f for f in dataclasses.fields(section)}
        for key, value in (values or {}).items():
            if key not in known:
                raise ConfigError(f"unknown key {name}.{key}; known: {', '.join(known)}")
            setattr(section, key, float(value) if _field_type(known[key]) is float and
                    isinstance(value, int) and not isinstance(value, bool) else value)
    return validate(config)


def with_updates(config: MappingConfig, updates: dict[str, Any]) -> MappingConfig:
    """A validated copy with dotted-name overrides, e.g. {"loop.search_radius": 30.0} (runtime parameters)."""
    nested = config_to_dict(config)
    for name, value in updates.items():
        section, _, key = name.partition(".")
        nested.setdefault(section, {})[key] = value
    return config_from_dict(nested)


def config_to_dict(config: MappingConfig) -> dict:
    return dataclasses.asdict(config)


def load_config(path: str | Path) -> MappingConfig:
    import yaml

    with open(path) as stream:
        return config_from_dict(yaml.safe_load(stream))


def save_config(config: MappingConfig, path: str | Path) -> None:
    import yaml

    with open(path, "w") as stream:
        yaml.safe_dump(config_to_dict(config), stream, sort_keys=False)
