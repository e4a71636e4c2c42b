"""Pseudo ground truth from a user's own drive: posed scans, pairs along the path and revisits, each pair's
transform refined by ICP from the odometry prior and kept only when the refinement can be trusted.

Odometry is accurate over tens of metres, and ICP from it converges to centimetres when the two scans
overlap enough; it is trusted only when the result fits (fitness, residual), agrees with a second
refinement started from a displaced prior, and corrects the prior by no more than odometry can be off. The overlap labels of the losses are computed under the refined transform.

Part of the drive is held out: the path is cut into stretches of `stretch_m`, every `held_out_every`-th is
never trained on, and pairs that straddle a held-out and a training stretch are not used at all.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from tqdm import tqdm

from predator_ros.adapt.config import AdaptConfig
from predator_ros.data.pairs import ScanPair, VoxelizedScans, loop_pairs, relative_transform
from predator_ros.geometry.metrics import relative_rotation_error_deg, relative_translation_error
from predator_ros.geometry.pyramid import clean_cloud
from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.registration import IcpPointToPlane, RegistrationConfig
from predator_ros.training.data_spec import DataSpec, DriveSpec
from predator_ros.training.prepare import drive_pairs


class AdaptError(Exception):
    """A bag or setting adapt cannot use; str() is the one-line message for the user."""


@dataclass
class OdometryOptions:
    """The replay's odometry choices (predator-ros replay --help): topic, KISS-ICP, or ground truth + drift."""

    topic: str | None = None  # PointCloud2 topic
    fields: tuple[str, str, str] = ("x", "y", "z")
    odometry_topic: str | None = None
    ground_truth_topic: str | None = None
    kiss_icp: bool = False
    drift: tuple[float, float] = (0.02, 0.02)  # SCALE, YAW_DEG_PER_M of ground truth used as odometry


@dataclass
class Drive:
    """One bag's scans, one every `scan_spacing_m` of travel, voxelised and cropped as the network sees them."""

    name: str
    stamps: np.ndarray  # (N,) s
    T_odom_base: np.ndarray  # (N, 4, 4) odometry poses
    scans: list[np.ndarray]  # (M_i, 3) float32
    T_world_truth: np.ndarray | None  # (N, 4, 4) ground truth at the stamps (NaN where none), when the bag has it
    odometry: dict  # where the poses came from
    scans_read: int = 0
    dropped: Counter = field(default_factory=Counter)

    @property
    def travelled(self) -> np.ndarray:
        steps = np.linalg.norm(np.diff(self.T_odom_base[:, :3, 3], axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])

    @property
    def length_m(self) -> float:
        return float(self.travelled[-1]) if len(self.stamps) else 0.0


def read_drive(bag: str | Path, options: OdometryOptions, config: AdaptConfig, progress: bool = True) -> Drive:
    """Posed scans of one bag, with the replay's odometry choice; AdaptError when the bag cannot give any."""
    from predator_ros.bags.reader import ReplayError
    from predator_ros.evaluation import Drift, Trajectory
    from predator_ros.mapping import MappingConfig
    from predator_ros.mapping.odometry import OdometrySource
    from predator_ros.replay.session import prepare

    bag = Path(bag)
    args = SimpleNamespace(
        bag=bag,
        topic=options.topic,
        odometry_topic=options.odometry_topic,
        ground_truth_topic=options.ground_truth_topic,
        fields=tuple(options.fields),
        kiss_icp=options.kiss_icp,
        drift=Drift(*options.drift),
    )
    try:
        prepared = prepare(args, MappingConfig())
    except ReplayError as error:
        raise AdaptError(str(error)) from None
    source = OdometrySource(prepared.config.odometry)
    truth = Trajectory()
    stamps, poses, scans, dropped, read = [], [], [], Counter(), 0
    last_kept = None

    def keep(matched) -> None:
        nonlocal last_kept
        position = matched.T_odom_base[:3, 3]
        if last_kept is not None and np.linalg.norm(position - last_kept) < config.scan_spacing_m:
            return
        last_kept = position
        stamps.append(matched.stamp)
        poses.append(matched.T_odom_base)
        cloud = voxel_downsample(clean_cloud(matched.payload[:, :3], config.max_range), config.voxel_size)
        scans.append(cloud.astype(np.float32))

    bar = tqdm(total=prepared.bag.scan_count, desc=f"poses {bag.name}", unit="scan", disable=None if progress else True)
    try:
        for message in prepared.bag.messages():
            if message.kind == "scan":
                read += 1
                bar.update(1)
                if message.points is None or len(message.points) == 0:
                    dropped["unusable_cloud"] += 1
                    continue
                released = source.scan(message.stamp, message.points)
            elif message.kind == "odometry":
                released = source.odometry(message.stamp, message.T)
            else:
                truth.add(message.stamp, message.T)
                if prepared.drift is None:
                    continue
                released = source.odometry(message.stamp, prepared.drift.step(message.T))
            dropped.update(reason for _, reason in released.dropped)
            for matched in released.matched:
                keep(matched)
    except ReplayError as error:
        raise AdaptError(str(error)) from None
    finally:
        bar.close()
        source.close()
        prepared.bag.close()
    dropped.update({"no_odometry": source.buffer.pending})  # scans still waiting when the bag ended
    name = bag.resolve().name.removesuffix(".mcap")
    if not stamps:
        reasons = ", ".join(f"{k} {v}" for k, v in dropped.items() if v) or "none read"
        raise AdaptError(
            f"bag {bag} has no usable odometry: none of its {read} scans got a pose ({reasons}); "
            "choose a topic with --odometry-topic, or --kiss-icp"
        )
    stamps = np.array(stamps)
    T_world_truth = truth.poses_at(stamps).reshape(-1, 4, 4) if len(truth) else None
    return Drive(name, stamps, np.stack(poses), scans, T_world_truth, prepared.odometry, read, dropped)


def check_motion(drive: Drive, config: AdaptConfig) -> None:
    """AdaptError for a drive that does not move, or moves too little for any pair."""
    length = drive.length_m
    if length < config.min_motion_m:
        raise AdaptError(
            f"bag {drive.name} shows no motion: {length:.2f} m driven over {drive.scans_read} scans; "
            "adapt learns from pairs of scans taken metres apart"
        )
    if length < config.distance_bins[0]:
        raise AdaptError(
            f"bag {drive.name} is too short for any pair: {length:.1f} m driven, pairs need scans "
            f"{config.distance_bins[0]:g}-{config.distance_bins[-1]:g} m apart"
        )


def held_out_scans(drive: Drive, config: AdaptConfig) -> np.ndarray:
    """(N,) bool: the scans of every `held_out_every`-th stretch of path (the last of each group)."""
    stretch = (drive.travelled // config.stretch_m).astype(int)
    return stretch % config.held_out_every == config.held_out_every - 1


def candidate_pairs(drive: Drive, config: AdaptConfig) -> list[ScanPair]:
    """Pairs along the path in every distance bin, plus the revisits the pipeline proposes as loops, with
    their odometry transforms as the prior."""
    from predator_ros.mapping import MappingConfig

    edges = config.distance_bins
    along = []
    for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        spec = DataSpec(
            drive=DriveSpec(min_distance=lo, max_distance=hi, every=config.pair_every, per_scan=config.pairs_per_scan)
        )
        along += drive_pairs(drive.T_odom_base, spec, config.seed + k, lookahead=len(drive.stamps))
    loop = MappingConfig().loop
    revisits = loop_pairs(drive.T_odom_base, drive.stamps, loop.search_radius, loop.min_time_gap, loop.min_travel)
    return along + [p for p in revisits if p.source % config.loop_every == 0]  # a few per revisited place


@dataclass
class PseudoLabels:
    """The kept pairs of one drive, split into training and held-out, with what was dropped and why."""

    train: list[ScanPair]
    held_out: list[ScanPair]
    candidates: int
    straddling: int  # pairs with one scan held out and one not: not used
    dropped: Counter
    truth_errors: list[tuple[float, float]]  # (RTE m, RRE deg) of kept pairs against ground truth, when known
    held_out_truth: list[ScanPair] = field(default_factory=list)  # see truth_held_out


class Refiner:
    """Point-to-plane ICP from the prior, coarse (a wide threshold absorbs the odometry error) then fine; checked
    by the same refinement from a deliberately displaced prior: a well-constrained pair converges to the same
    pose from both (a corridor or a lone wall slides along itself and does not)."""

    def __init__(self, config: AdaptConfig):
        self.config = config
        coarse = RegistrationConfig(
            voxel_size=config.voxel_size, refine_distance=config.coarse_distance_m, refine_max_iterations=40
        )
        self.coarse, self.fine = (
            IcpPointToPlane(coarse),
            IcpPointToPlane(coarse.replace(refine_distance=config.fine_distance_m)),
        )
        offset = config.check_offset_m / np.sqrt(2.0)
        self.T_displacement = from_xyz_rpy(offset, -offset, 0.0, 0.0, 0.0, np.radians(config.check_yaw_deg))

    def _two_stage(self, source, target, T_prior: np.ndarray):
        start = self.coarse.register(source, target, T_prior).T_target_source
        return self.fine.register(source, target, start)

    def refine(self, source: np.ndarray, target: np.ndarray, T_prior: np.ndarray) -> tuple[np.ndarray, str]:
        """(refined T_target_source, "") or (prior, reason it is not trusted)."""
        c = self.config
        label = self._two_stage(source, target, T_prior)
        T = label.T_target_source
        if label.fitness < c.min_fitness:
            return T_prior, "low_fitness"
        if label.rmse > c.max_rmse_m:
            return T_prior, "high_residual"
        if (
            relative_translation_error(T[:3, 3], T_prior[:3, 3]) > c.max_correction_m
            or relative_rotation_error_deg(T, T_prior) > c.max_correction_deg
        ):
            return T_prior, "large_correction"
        check = self._two_stage(source, target, T_prior @ self.T_displacement).T_target_source
        if (
            relative_translation_error(T[:3, 3], check[:3, 3]) > c.max_disagreement_m
            or relative_rotation_error_deg(T, check) > c.max_disagreement_deg
        ):
            return T_prior, "refinements_disagree"
        return T, ""


def pseudo_label(drive: Drive, config: AdaptConfig, progress: bool = True) -> PseudoLabels:
    """Refine, check and overlap-label the candidate pairs of a drive; split them into training and held-out."""
    held = held_out_scans(drive, config)
    candidates = candidate_pairs(drive, config)
    usable = [p for p in candidates if held[p.source] == held[p.target]]
    scans = VoxelizedScans(lambda i: drive.scans[i], config.voxel_size, cache_size=len(drive.scans))
    refiner = Refiner(config)
    train, held_out, dropped, truth_errors = [], [], Counter(), []
    for pair in tqdm(usable, desc=f"pseudo ground truth {drive.name}", unit="pair", disable=None if progress else True):
        T, reason = refiner.refine(scans.points(pair.source), scans.points(pair.target), pair.T_target_source)
        overlap = scans.overlap(pair.source, pair.target, T) if not reason else 0.0
        if not reason and overlap < config.min_overlap:
            reason = "low_overlap"
        if reason:
            dropped[reason] += 1
            continue
        labelled = pair.labelled(overlap, T)
        (held_out if held[pair.source] else train).append(labelled)
        if drive.T_world_truth is not None:
            truth = relative_transform(drive.T_world_truth, pair.source, pair.target)
            if np.isfinite(truth).all():
                truth_errors.append(
                    (relative_translation_error(T[:3, 3], truth[:3, 3]), relative_rotation_error_deg(T, truth))
                )
    held_out_truth = truth_held_out(drive, [p for p in usable if held[p.source]], scans, config)
    return PseudoLabels(
        train, held_out, len(candidates), len(candidates) - len(usable), dropped, truth_errors, held_out_truth
    )


def truth_held_out(drive: Drive, pairs: list[ScanPair], scans: VoxelizedScans, config: AdaptConfig) -> list[ScanPair]:
    """The held-out candidates labelled by the bag's ground truth (none without one): every pair with enough
    overlap under it, also those whose ICP refinement was not trusted (the hard ones), so the held-out recall
    can be checked against the exact transforms and not only the pseudo labels."""
    if drive.T_world_truth is None:
        return []
    labelled = []
    for pair in pairs:
        T = relative_transform(drive.T_world_truth, pair.source, pair.target)
        if np.isfinite(T).all() and (overlap := scans.overlap(pair.source, pair.target, T)) >= config.min_overlap:
            labelled.append(pair.labelled(overlap, T))
    return labelled
