"""Registration pairs of the few real scans of ../shared/real (data/real_scans.py), with their references:
the HDL-32E pair against its reference; pairs of the HDL-64E drive at increasing separation, against the
KISS-ICP poses refined by point-to-plane ICP; all pairs of the 6 consecutive KITTI scans, against
consecutive ICP steps chained and refined by ICP. What `predator-ros benchmark real-scans` registers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from predator_ros.data.kitti import read_poses
from predator_ros.data.pairs import ScanPair, overlap_ratio, refine_ground_truth, relative_transform
from predator_ros.data.real_scans import DRIVE, HDL32_PAIR, KITTI_6, load_scans
from predator_ros.evaluation.registration import BenchmarkPair
from predator_ros.registration import IcpPointToPlane, RegistrationConfig

SEPARATION_BINS = (0.0, 3.0, 6.0, 9.0, 12.0, 15.0, 18.0)  # m between the drive's scans; it is 17 m long


def xyz(scans: list[np.ndarray]) -> list[np.ndarray]:
    return [scan[:, :3].astype(np.float64) for scan in scans]


def _pair(source: int, target: int, T_target_source: np.ndarray, clouds: list[np.ndarray], group: str, name: str):
    overlap = overlap_ratio(clouds[source], clouds[target], T_target_source)
    return BenchmarkPair(name, ScanPair(source, target, T_target_source, overlap, "real").labelled(overlap), (group,))


def drive_pairs(clouds: list[np.ndarray], poses: np.ndarray, per_bin: int) -> list[BenchmarkPair]:
    """Up to `per_bin` pairs per separation bin, spread evenly over the drive; references refined by ICP."""
    chosen = []
    for low, high in zip(SEPARATION_BINS[:-1], SEPARATION_BINS[1:]):
        candidates = [
            (target, source)
            for target in range(len(poses))
            for source in range(target + 1, len(poses))
            if low <= np.linalg.norm(poses[source, :3, 3] - poses[target, :3, 3]) < high
        ]
        if not candidates:
            continue
        picks = np.unique(np.linspace(0, len(candidates) - 1, min(per_bin, len(candidates))).round().astype(int))
        for target, source in (candidates[k] for k in picks):
            T = refine_ground_truth(clouds[source], clouds[target], relative_transform(poses, source, target))
            chosen.append(_pair(source, target, T, clouds, f"drive {low:g}-{high:g} m", DRIVE))
    return chosen


def chained_icp_poses(clouds: list[np.ndarray]) -> np.ndarray:
    """T_scan0_scan_i from point-to-plane ICP between consecutive scans (from identity: they are < 1 m apart)."""
    icp = IcpPointToPlane(RegistrationConfig())
    poses = [np.eye(4)]
    for previous, current in zip(clouds[:-1], clouds[1:]):
        poses.append(poses[-1] @ icp.register(current, previous).T_target_source)
    return np.array(poses)


def kitti_pairs(clouds: list[np.ndarray]) -> list[BenchmarkPair]:
    poses = chained_icp_poses(clouds)
    return [
        _pair(
            source,
            target,
            refine_ground_truth(clouds[source], clouds[target], relative_transform(poses, source, target)),
            clouds,
            "KITTI 6 scans",
            KITTI_6,
        )
        for target in range(len(clouds))
        for source in range(target + 1, len(clouds))
    ]


def separation(pair: ScanPair) -> float:
    return float(np.linalg.norm(pair.T_target_source[:3, 3]))


def real_scan_pairs(folder: Path, per_bin: int) -> tuple[list[BenchmarkPair], dict[str, list[np.ndarray]], float]:
    """(the pairs, the clouds of each recording by name, the HDL-64E drive's length in m by its poses)."""
    drive = xyz(load_scans(folder / f"{DRIVE}.npz"))
    drive_poses = read_poses(folder / f"{DRIVE}_poses_kiss_icp.txt")
    hdl32 = xyz(load_scans(folder / f"{HDL32_PAIR}.npz"))
    kitti = xyz(load_scans(folder / f"{KITTI_6}.npz"))
    pairs = [
        _pair(0, 1, np.loadtxt(folder / f"{HDL32_PAIR}_T_target_source.txt"), hdl32, "HDL-32E pair", HDL32_PAIR),
        *drive_pairs(drive, drive_poses, per_bin),
        *kitti_pairs(kitti),
    ]
    drive_length = float(np.linalg.norm(np.diff(drive_poses[:, :3, 3], axis=0), axis=1).sum())
    return pairs, {DRIVE: drive, HDL32_PAIR: hdl32, KITTI_6: kitti}, drive_length
