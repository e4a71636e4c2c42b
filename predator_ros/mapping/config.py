"""Typed configuration of the mapping core, with ranges and descriptions on every field.

Sections follow the pipeline: keyframe -> loop -> acceptance -> pose_graph, plus the odometry front end, the
verification queue, the scan input checks and relocalization. Every field carries its description and inclusive
range (or its choices, as a Literal), so the ROS node declares its parameters from `parameter_specs()` and node,
replay and storage validate through the same models (predator_ros/config.py). Frames are a node concern and live
there.
"""

from __future__ import annotations

from typing import Literal, Self

from pydantic import Field, model_validator

from predator_ros.config import ConfigError, ConfigModel, ParameterSpec, with_updates
from predator_ros.config import parameter_specs as _specs


class KeyframeConfig(ConfigModel):
    distance: float = Field(
        1.5, ge=0.05, le=100.0, description=("New keyframe when the base moved this far since the last one (m)")
    )
    angle_deg: float = Field(
        15.0, ge=0.5, le=180.0, description=("New keyframe when the base turned this much since the last one (deg)")
    )
    backlog_widening: float = Field(
        1.0,
        ge=0.0,
        le=100.0,
        description=(
            "While the worker is busy (measuring odometry edges or verifying), each keyframe still waiting for its "
            "edge widens the next one's distance and angle by this fraction, so that a slow CPU makes fewer keyframes "
            "instead of falling behind the sensor; 0: fixed spacing. The offline replay verifies between scans, so it "
            "never widens; nor do odometry edges taken as they are (pose_graph.odometry_edges)"
        ),
    )
    voxel_size: float = Field(0.3, ge=0.01, le=5.0, description="Voxel size of the stored keyframe cloud (m)")
    max_count: int = Field(
        5000,
        ge=2,
        le=10_000_000,
        description=("Keyframes kept at all; the oldest are dropped beyond (poses stay in the graph)"),
    )
    max_clouds: int = Field(
        2000, ge=2, le=10_000_000, description=("Keyframes keeping their cloud; the oldest clouds are dropped beyond")
    )
    max_encodings: int = Field(
        200,
        ge=1,
        le=10_000_000,
        description=("Keyframes keeping a cached PREDATOR encoding; the oldest are dropped beyond"),
    )

    @model_validator(mode="after")
    def _eviction_order(self) -> Self:
        if not self.max_encodings <= self.max_clouds <= self.max_count:
            raise ValueError(
                f"need max_encodings ({self.max_encodings}) <= max_clouds ({self.max_clouds}) <= "
                f"max_count ({self.max_count}), since encodings are evicted before clouds before "
                "keyframes"
            )
        return self


class LoopConfig(ConfigModel):
    search_radius: float = Field(
        25.0,
        ge=0.5,
        le=1000.0,
        description=(
            "Candidates lie within this distance of the new keyframe (m), also right after a loop; wider than ICP "
            "tools use since PREDATOR registers low-overlap pairs (revisits 30-40 m aside, 10 % overlap); 20-50"
        ),
    )
    search_radius_growth: float = Field(
        0.05,
        ge=0.0,
        le=1.0,
        description=(
            "The radius grows by this per metre driven between the two keyframes since the last accepted loop: room for "
            "odometry drift (m/m)"
        ),
    )
    max_search_radius: float = Field(
        75.0, ge=0.5, le=1000.0, description="Cap on the grown search radius (m); at least search_radius"
    )
    min_travel: float = Field(
        50.0, ge=0.0, le=1e6, description=("Candidates are at least this far back along the path (m)")
    )
    min_time_gap: float = Field(
        2.0,
        ge=0.0,
        le=1e7,
        description=(
            "Candidates are at least this much older than the new keyframe (s); min_travel does the gating, this only "
            "guards against standing still"
        ),
    )
    max_candidates: int = Field(
        3,
        ge=1,
        le=100,
        description=("Candidates per keyframe: the closest of each earlier pass, then the next closest"),
    )
    min_interval: int = Field(
        5,
        ge=0,
        le=100_000,
        description=(
            "No new loop search for this many keyframes after an accepted loop: a revisit adds a loop every "
            "min_interval keyframes, spread along it; 1-5 (more: fewer verifications, fewer loops)"
        ),
    )
    place_recognition: Literal["none", "scan_context", "map_closures"] = Field(
        "scan_context",
        description=(
            "Second candidate source, by appearance and with no position prior: 'scan_context' (numpy), 'map_closures' "
            "(needs the map-closures package) or 'none' (radius search only)"
        ),
    )
    place_recognition_top_k: int = Field(
        3, ge=1, le=100, description=("Candidates per keyframe from place recognition, besides the radius search's")
    )
    place_recognition_max_distance: float = Field(
        0.3,
        ge=0.0,
        le=1.0,
        description=(
            "Place-recognition candidates need a descriptor distance at most this (scan_context: 1 - column cosine; "
            "map_closures: 1 / ORB inliers)"
        ),
    )
    place_recognition_local_map: int = Field(
        3,
        ge=1,
        le=100,
        description=(
            "Keyframes stacked (by odometry) into each descriptor; a few fill the grid of a sparse 16-beam scan"
        ),
    )

    @model_validator(mode="after")
    def _radius_bounds(self) -> Self:
        if self.max_search_radius < self.search_radius:
            raise ValueError(
                f"need search_radius ({self.search_radius}) <= max_search_radius ({self.max_search_radius}): "
                "the cap bounds the radius as it grows from search_radius"
            )
        return self


class AcceptanceConfig(ConfigModel):
    """Evidence a loop needs (mapping/acceptance.py). Defaults calibrated on held-out pairs with hard
    negatives: `python launchless_scripts/calibrate_acceptance.py` (docs/BENCHMARKS.md#acceptance)."""

    min_overlap: float = Field(
        0.1, ge=0.0, le=1.0, description=("Min mean predicted overlap of each cloud (skipped when not predicted)")
    )
    min_inliers: int = Field(
        60,
        ge=0,
        le=10_000_000,
        description=("Prior-free estimate: min feature correspondences within agreement_distance of the pose"),
    )
    min_inlier_ratio: float = Field(
        0.03, ge=0.0, le=1.0, description=("Prior-free estimate: min share of the correspondences that are inliers")
    )
    min_overlap_agreement: float = Field(
        0.35,
        ge=0.0,
        le=1.0,
        description=(
            "Prior-free estimate: min overlap-weighted share of each cloud's structure points (not ground) with a "
            "partner under the pose (skipped when overlap is not predicted)"
        ),
    )
    min_prior_support: int = Field(
        30,
        ge=0,
        le=10_000_000,
        description=(
            "From-prior estimate: min feature correspondences of the prior-free estimate within agreement_distance of "
            "its pose"
        ),
    )
    min_prior_agreement: float = Field(
        0.3, ge=0.0, le=1.0, description=("From-prior estimate: min overlap agreement, as min_overlap_agreement")
    )
    agreement_distance: float = Field(
        0.6, ge=0.01, le=10.0, description=("Distance for inliers and overlap agreement (m)")
    )
    min_fitness: float = Field(
        0.05, ge=0.0, le=1.0, description=("Min share of source points with a target neighbour after refinement")
    )
    max_rmse: float = Field(0.5, ge=0.001, le=100.0, description="Max refinement RMSE of the neighbour distances (m)")
    prior_hypothesis: bool = Field(
        True,
        description=(
            "Also run ICP from the loop-corrected odometry prior; taken when the prior-free estimate fails and ICP stays "
            "within the drift tolerance"
        ),
    )
    translation_drift: float = Field(
        0.05, ge=0.0, le=1.0, description=("From-prior estimate: odometry translation drift per metre travelled (m/m)")
    )
    rotation_drift_deg: float = Field(
        0.05, ge=0.0, le=10.0, description=("From-prior estimate: odometry heading drift per metre travelled (deg/m)")
    )
    min_translation_tolerance: float = Field(
        1.0, ge=0.0, le=1000.0, description=("From-prior estimate: allowed deviation from odometry on short paths (m)")
    )
    min_rotation_tolerance_deg: float = Field(
        5.0, ge=0.0, le=180.0, description=("From-prior estimate: allowed rotation deviation on short paths (deg)")
    )
    max_translation_tolerance: float = Field(
        20.0, ge=0.0, le=10000.0, description=("From-prior estimate: cap on the allowed translation deviation (m)")
    )
    max_rotation_tolerance_deg: float = Field(
        45.0, ge=0.0, le=180.0, description=("From-prior estimate: cap on the allowed rotation deviation (deg)")
    )

    @model_validator(mode="after")
    def _tolerances_ordered(self) -> Self:
        if (
            self.min_translation_tolerance > self.max_translation_tolerance
            or self.min_rotation_tolerance_deg > self.max_rotation_tolerance_deg
        ):
            raise ValueError("min_*_tolerance must not exceed max_*_tolerance")
        return self


class PoseGraphConfig(ConfigModel):
    enabled: bool = Field(True, description="Optimise a pose graph over odometry and loop edges (needs gtsam)")
    odometry_sigma_translation: float = Field(
        0.05, ge=1e-6, le=100.0, description="Std dev of an odometry edge translation, scan-matched or not (m)"
    )
    odometry_sigma_rotation_deg: float = Field(
        0.5,
        ge=1e-6,
        le=180.0,
        description=(
            "Std dev of the rotation of an odometry edge taken as an odometry topic gives it (deg): wheel or IMU "
            "odometry drifts in heading"
        ),
    )
    matched_sigma_rotation_deg: float = Field(
        0.05,
        ge=1e-6,
        le=180.0,
        description=(
            "Std dev of the rotation of an odometry edge measured by scan matching (deg): KISS-ICP's own, or "
            "re-measured by edge ICP. Scan matching holds the heading far better than wheel odometry: at 0.5 deg "
            "correct loops bent a good KISS-ICP path through the edges' rotations (ATE 0.07 -> 0.16 m)"
        ),
    )
    odometry_edges: Literal["auto", "icp", "odometry"] = Field(
        "auto",
        description=(
            "Edges between consecutive keyframes: 'icp' re-measures each by point-to-plane ICP of the new keyframe "
            "against the last keyframes, started at the odometry motion (fixes odometry scale and heading drift, which "
            "loops cannot observe); 'odometry' takes the odometry motion as it is; 'auto': 'odometry' when the "
            "odometry is KISS-ICP's (already scan-to-map ICP: re-measuring cost half a core on 64 beams and gained "
            "nothing), else 'icp'"
        ),
    )
    edge_icp_voxel_size: float = Field(
        1.0, ge=0.05, le=5.0, description="Edge ICP: the clouds are voxelised at this size first (m); coarser is faster"
    )
    edge_icp_distance: float = Field(1.0, ge=0.01, le=10.0, description="Edge ICP: max correspondence distance (m)")
    edge_icp_iterations: int = Field(30, ge=1, le=1000, description="Edge ICP: iterations at most")
    edge_local_map_keyframes: int = Field(
        10,
        ge=1,
        le=50,
        description="Edge ICP: the new keyframe is registered to the clouds of this many keyframes before it",
    )
    edge_min_fitness: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="Edge ICP: below this fraction of the new cloud's points with a partner, keep the odometry edge",
    )
    edge_min_constraint: float = Field(
        0.01,
        ge=0.0,
        le=0.34,
        description=(
            "Edge ICP: keep the odometry edge when the weakest eigenvalue of the mean n n^T of the matched normals is "
            "below this (a direction the geometry does not constrain: tunnel, open field); 1/3 is isotropic"
        ),
    )
    edge_max_deviation_translation: float = Field(
        0.5,
        ge=0.0,
        le=100.0,
        description="Edge ICP: keep the odometry edge when ICP moved further than this from it (m)",
    )
    edge_max_deviation_rotation_deg: float = Field(
        5.0,
        ge=0.0,
        le=180.0,
        description="Edge ICP: keep the odometry edge when ICP turned further than this from it (deg)",
    )
    loop_sigma_translation: float = Field(0.2, ge=1e-6, le=100.0, description="Std dev of a loop edge translation (m)")
    loop_sigma_rotation_deg: float = Field(2.0, ge=1e-6, le=180.0, description="Std dev of a loop edge rotation (deg)")
    robust_kernel: Literal["gnc", "cauchy", "huber", "none"] = Field(
        "gnc",
        description=(
            "Loop-edge robustness: 'gnc' rejects loops inconsistent with odometry and the other loops (reported as "
            "rejected); 'cauchy'/'huber' only bound their pull; 'none' only for diagnosis"
        ),
    )
    gnc_inlier_probability: float = Field(
        0.9999,
        ge=0.5,
        le=0.999999,
        description=(
            "GNC keeps a loop edge whose residual is below this chi-square quantile (6 dof) of the loop noise"
        ),
    )
    kernel_width: float = Field(
        3.0, ge=0.1, le=100.0, description=("Cauchy/Huber kernel width in loop-noise standard deviations")
    )
    optimize_every: int = Field(1, ge=1, le=100_000, description="Optimise after this many accepted loops")
    max_iterations: int = Field(100, ge=1, le=10000, description="Levenberg-Marquardt iterations per optimisation")


class OdometryConfig(ConfigModel):
    source: Literal["topic", "kiss_icp"] = Field(
        "topic",
        description=("'topic': poses given with each scan or by add_odometry; 'kiss_icp': internal LiDAR odometry"),
    )
    max_stamp_gap: float = Field(
        0.5, ge=0.001, le=60.0, description=("Max time between the two odometry poses a scan is interpolated from (s)")
    )
    hold_time: float = Field(
        2.0,
        ge=0.0,
        le=60.0,
        description=(
            "How long a scan waits for odometry before it is dropped (s); 2 s rides out a Fast DDS resend of a lost "
            "reliable sample"
        ),
    )
    history: float = Field(30.0, ge=0.1, le=3600.0, description="Odometry history kept for matching (s)")
    kiss_icp_max_range: float = Field(
        100.0, ge=1.0, le=1000.0, description=("KISS-ICP: ignore points farther than this (m)")
    )
    kiss_icp_min_range: float = Field(
        1.0, ge=0.0, le=100.0, description=("KISS-ICP: ignore points closer than this, e.g. the vehicle (m)")
    )
    kiss_icp_voxel_size: float = Field(1.0, ge=0.01, le=10.0, description="KISS-ICP: voxel size of its local map (m)")
    kiss_icp_max_points_per_voxel: int = Field(
        5,
        ge=1,
        le=100,
        description=(
            "KISS-ICP: points its local map keeps per voxel; each ICP step searches them all. 5 (KISS-ICP's own: 20) "
            "halves its CPU on 64-beam clouds, which lets it keep up at 10 Hz on 2 cores, and drifted less on the "
            "held-out drives without the generator's hairpin turns; on those with them, 20 lost its track least "
            "(docs/BENCHMARKS.md)"
        ),
    )
    kiss_icp_process: bool = Field(
        False,
        description=(
            "KISS-ICP in a child process, so its long calls (which hold Python's lock) never stall the other threads; "
            "the node always does this"
        ),
    )
    # An odometry break (the track of KISS-ICP lost): counted in ~/stats (odometry_breaks), logged, and the scan
    # starts a new odometry segment with no edge to the keyframes before (pipeline.py).
    break_gap_periods: float = Field(
        3.5,
        ge=1.5,
        le=1000.0,
        description=(
            "KISS-ICP: a gap between the scans it registered longer than this many scan periods (the recent typical "
            "one) is an odometry break, e.g. clouds shed by a node that falls behind; KISS-ICP then starts afresh in a "
            "new odometry segment (odometry_breaks in ~/stats)"
        ),
    )
    break_max_speed: float = Field(
        60.0,
        ge=0.1,
        le=1000.0,
        description=(
            "KISS-ICP: a step between two scans faster than this is a failed registration, an odometry break (m/s)"
        ),
    )
    break_max_turn_rate_deg: float = Field(
        360.0,
        ge=1.0,
        le=100_000.0,
        description=(
            "KISS-ICP: a step between two scans turning faster than this is a failed registration, an odometry break "
            "(deg/s)"
        ),
    )


class QueueConfig(ConfigModel):
    size: int = Field(16, ge=1, le=100_000, description="Candidates waiting for verification at most")
    drop_policy: Literal["drop_oldest", "drop_newest", "drop_crowded"] = Field(
        "drop_crowded",
        description=(
            "When full: 'drop_crowded' drops the oldest candidate of a revisit that has a newer one waiting (each "
            "revisit keeps its newest candidates: a long revisit does not flush the one before it), 'drop_oldest' "
            "keeps the newest candidates (the robot is there now), 'drop_newest' refuses new ones"
        ),
    )


class ScanConfig(ConfigModel):
    max_points: int = Field(
        300_000,
        ge=1000,
        le=100_000_000,
        description=(
            "Point budget of a scan: bigger clouds are thinned evenly to this many points before odometry (a 64-beam "
            "scan has about 120k)"
        ),
    )
    min_points: int = Field(10, ge=1, le=1_000_000, description="Scans with fewer usable points are rejected")
    min_extent: float = Field(
        1.0,
        ge=0.0,
        le=1000.0,
        description=(
            "Scans whose points all fit in a box this small (longest side, m) are rejected as degenerate, e.g. all "
            "points identical"
        ),
    )
    max_range: float = Field(
        1000.0, ge=1.0, le=1e7, description=("Points farther than this from the sensor are dropped as garbage (m)")
    )
    time_field: str = Field(
        "none",
        min_length=1,
        max_length=64,
        description=(
            "Per-point time field of the clouds, for deskewing each keyframe with the odometry's last scan step: 'none' "
            "(the default) uses clouds as they arrive, right for drivers that deskew and for simulators that take a "
            "scan at one instant, even with a time field; 'auto' takes the first of t, time, timestamp, offset_time "
            "that a cloud has (Ouster, Velodyne, Hesai/RoboSense, Livox); a name takes that field. Set it for a "
            "spinning LiDAR whose clouds are not deskewed: at 20 m/s a 0.1 s sweep smears by 2 m. Integer fields are "
            "ns, float ones s"
        ),
    )
    max_sweep_s: float = Field(
        0.5,
        ge=0.001,
        le=10.0,
        description=(
            "Point times spanning longer than this (s) are not one sweep's: such a scan is used as it is, not deskewed "
            "(counted as not_deskewed)"
        ),
    )
    max_turn_error: float = Field(
        2.0,
        ge=0.0,
        le=180.0,
        description=(
            "Deskewing assumes the last scan step's turn rate lasts through the sweep. When it changed from the step "
            "before so much that the same change again would turn the sweep's end by more than this (deg), e.g. a spin "
            "that starts or stops, the scan is smeared beyond repair and is not made a keyframe (counted as turning; "
            "the next scan that moved enough is). A car changes its turn rate by a few deg/s a step: 0.1-0.5 deg over "
            "a 0.1 s sweep"
        ),
    )
    backlog: int = Field(
        30,
        ge=1,
        le=1000,
        description=(
            "Node: received scans waiting to be processed, at most; beyond, one waiting scan is shed (counted), chosen "
            "so that the scans kept are spread evenly (the newest always stays): under overload the odometry gets every "
            "second or third scan, gaps it bridges, rather than one long gap. 30 (3 s at 10 Hz) absorbs the slow "
            "stretches of KISS-ICP (turns) and of verification on 2 cores: every cloud of a 64-beam drive (docs/"
            "BENCHMARKS.md); 10 shed 3-16 of 360"
        ),
    )
    backlog_mb: float = Field(
        256.0,
        ge=1.0,
        le=100_000.0,
        description=(
            "Node: the waiting scans' messages take at most this much memory (MB), whatever their size; beyond, a "
            "waiting scan is shed as for scan.backlog (the newest is always kept). 256 MB holds about 10 "
            "clouds of 1.5 M points"
        ),
    )
    max_stamp_jump: float = Field(
        60.0,
        ge=0.001,
        le=1e9,
        description=(
            "A scan stamped more than this after the last accepted scan is refused (counted as stamp_jump), like one "
            "not after it (stamp_not_increasing), so one wild stamp costs one scan (s). Odometry messages likewise: "
            "more than this after the newest one, or more than odometry.max_stamp_gap before it, are refused "
            "(odometry_stamp_jump, odometry_stamp_not_increasing)"
        ),
    )
    timeline_restart: int = Field(
        5,
        ge=2,
        le=10_000,
        description=(
            "Refused stamps in a row that agree among themselves (each after the one before, by at most "
            "max_stamp_jump) are a new timeline (a clock jump, a restarted driver or bag): the last of them is taken "
            "and mapping goes on in a new session, i.e. a new odometry segment (logged; timeline_restarts in "
            "~/stats). Odometry messages the same way: their history is dropped (odometry_timeline_restarts)"
        ),
    )


class RelocalizationConfig(ConfigModel):
    on_start: bool = Field(
        False,
        description=(
            "With load_directory: find the first scans in the loaded map (no prior) before mapping on, so a restarted "
            "robot continues in the saved map frame"
        ),
    )
    start_attempts: int = Field(
        5, ge=1, le=1000, description=("Scans tried at start-up before giving up (then mapping goes on unrelocalized)")
    )
    time_budget_s: float = Field(
        2.0,
        ge=0.1,
        le=600.0,
        description=(
            "A relocalization starts no further look-alike keyframe once another could not finish within this (s); "
            "the first is always tried"
        ),
    )


class MappingConfig(ConfigModel):
    keyframe: KeyframeConfig = KeyframeConfig()
    loop: LoopConfig = LoopConfig()
    acceptance: AcceptanceConfig = AcceptanceConfig()
    pose_graph: PoseGraphConfig = PoseGraphConfig()
    odometry: OdometryConfig = OdometryConfig()
    queue: QueueConfig = QueueConfig()
    scan: ScanConfig = ScanConfig()
    relocalization: RelocalizationConfig = RelocalizationConfig()

    @property
    def icp_edges(self) -> bool:
        """Whether the odometry edges are re-measured by ICP (pose_graph.odometry_edges, 'auto' resolved)."""
        edges = self.pose_graph.odometry_edges
        return edges == "icp" or (edges == "auto" and self.odometry.source != "kiss_icp")


def parameter_specs(config: MappingConfig | None = None) -> list[ParameterSpec]:
    """Every leaf field as (dotted name, value of `config` or the default, type, range, choices, description)."""
    return _specs(config or MappingConfig())


__all__ = [
    "AcceptanceConfig",
    "ConfigError",
    "KeyframeConfig",
    "LoopConfig",
    "MappingConfig",
    "OdometryConfig",
    "ParameterSpec",
    "PoseGraphConfig",
    "QueueConfig",
    "RelocalizationConfig",
    "ScanConfig",
    "parameter_specs",
    "with_updates",
]
