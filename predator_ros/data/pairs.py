"""Scan pairs for training and evaluation: overlap ratio (Eq. 1), the KITTI 10 m protocol, loops.

Overlap follows Eq. 1 of the paper on voxelised clouds: the fraction of source points whose nearest
target point, after the ground-truth transform, lies within v. We tie v to the voxel size,
v = 1.5 V, which is the paper's overlap radius r_o for both 3DMatch (0.0375 at V = 0.025) and KITTI
(0.45 at V = 0.3): two independent voxel samplings of one surface are about V apart, so 1.5 V counts
them as overlapping while a one-voxel gap between surfaces does not.

Pairs are directed: `source` is registered into `target` by `T_target_source`. The KITTI protocol
(FCGF, D3Feat) pairs scan i with the first later scan at least 10 m away and continues after that
scan; loop pairs take a later scan as source (the query) and an earlier, nearby one as target.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from tqdm import tqdm

from predator_ros.geometry.metrics import overlap_fraction
from predator_ros.geometry.transforms import invert
from predator_ros.geometry.voxel import voxel_downsample

OVERLAP_TOLERANCE_IN_VOXELS = 1.5
BUCKETS = ("<10", "10-30", "30-60", ">60")
PAIR_KINDS = ("kitti10m", "loop")


def overlap_bucket(overlap: float) -> str:
    """'<10', '10-30', '30-60' or '>60' (percent), the low/medium/high overlap regimes of the paper."""
    if not np.isfinite(overlap):
        raise ValueError(f"overlap must be a finite number, got {overlap}")
    edges = np.array([0.1, 0.3, 0.6])
    return BUCKETS[int(np.searchsorted(edges, overlap, side="right"))]


@dataclass(eq=False)
class ScanPair:
    """A directed pair of scan indices with the transform taking source points into the target frame."""

    source: int
    target: int
    T_target_source: np.ndarray
    overlap: float = float("nan")
    kind: str = "kitti10m"
    bucket: str = ""  # empty until the pair is labelled with its overlap

    def labelled(self, overlap: float, T_target_source: np.ndarray | None = None) -> ScanPair:
        T = self.T_target_source if T_target_source is None else T_target_source
        return ScanPair(self.source, self.target, T, float(overlap), self.kind, overlap_bucket(overlap))


def default_tolerance(voxel_size: float) -> float:
    return OVERLAP_TOLERANCE_IN_VOXELS * voxel_size


def overlap_ratio(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    T_target_source: np.ndarray,
    voxel_size: float = 0.3,
    tolerance: float | None = None,
) -> float:
    """Eq. 1 on voxelised clouds: share of source points within v of the target (v = 1.5 V default)."""
    tolerance = default_tolerance(voxel_size) if tolerance is None else tolerance
    source = voxel_downsample(np.asarray(source_xyz, dtype=float)[:, :3], voxel_size)
    target = voxel_downsample(np.asarray(target_xyz, dtype=float)[:, :3], voxel_size)
    return overlap_fraction(source, target, T_target_source, tolerance)


def mutual_overlap(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    T_target_source: np.ndarray,
    voxel_size: float = 0.3,
    tolerance: float | None = None,
) -> tuple[float, float]:
    """Overlap in both directions: (relative to the source, relative to the target)."""
    forward = overlap_ratio(source_xyz, target_xyz, T_target_source, voxel_size, tolerance)
    backward = overlap_ratio(target_xyz, source_xyz, invert(T_target_source), voxel_size, tolerance)
    return forward, backward


@dataclass
class VoxelizedScans:
    """Voxelise each scan once and keep its KD-tree, so a scan shared by many pairs costs one load.

    `load_xyz(i)` returns the (N, >=3) points of scan i, e.g. `lambda i: sequence.scan(i)[:, :3]`.
    The least recently used scans are evicted beyond `cache_size` (memory stays bounded on long runs).
    """

    load_xyz: Callable[[int], np.ndarray]
    voxel_size: float = 0.3
    cache_size: int = 256
    _cache: OrderedDict = field(default_factory=OrderedDict, repr=False)

    def _entry(self, index: int) -> tuple[np.ndarray, cKDTree]:
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        points = voxel_downsample(np.asarray(self.load_xyz(index), dtype=float)[:, :3], self.voxel_size)
        self._cache[index] = (points, cKDTree(points))
        if len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return self._cache[index]

    def points(self, index: int) -> np.ndarray:
        return self._entry(index)[0]

    def overlap(self, source: int, target: int, T_target_source: np.ndarray, tolerance: float | None = None) -> float:
        tolerance = default_tolerance(self.voxel_size) if tolerance is None else tolerance
        target_points, target_tree = self._entry(target)
        return overlap_fraction(self.points(source), target_points, T_target_source, tolerance, target_tree=target_tree)


def relative_transform(poses: np.ndarray, source: int, target: int) -> np.ndarray:
    """T_target_source from world poses T_world_i: inv(T_world_target) @ T_world_source."""
    return invert(poses[target]) @ poses[source]


def kitti_pairs(
    poses: np.ndarray, min_distance: float = 10.0, max_lookahead: int = 100, stride: int | None = None
) -> list[ScanPair]:
    """The FCGF/D3Feat KITTI protocol: scan i with the first later scan >= min_distance away.

    With `stride=None` the walk continues after the paired scan (disjoint pairs, the evaluation
    protocol); an integer stride starts a pair every `stride` scans instead (denser training pairs).
    Scans with no partner within `max_lookahead` scans (e.g. a stop) are skipped.
    """
    positions = np.asarray(poses)[:, :3, 3]
    pairs, i = [], 0
    while i < len(positions) - 1:
        window = positions[i + 1 : i + 1 + max_lookahead]
        far = np.flatnonzero(np.linalg.norm(window - positions[i], axis=1) >= min_distance)
        if len(far) == 0:
            i += 1
            continue
        j = i + 1 + int(far[0])
        pairs.append(ScanPair(i, j, relative_transform(poses, i, j), kind="kitti10m"))
        i = j + 1 if stride is None else i + stride
    return pairs


def loop_pairs(
    poses: np.ndarray,
    times: np.ndarray,
    radius: float = 30.0,
    min_time_gap: float = 30.0,
    min_travel: float = 50.0,
    max_per_scan: int = 3,
) -> list[ScanPair]:
    """Revisits: scans near in space (within radius) but far apart in time and in distance travelled.

    Both limits must hold, so a vehicle parked for a minute does not make loops. Each later scan j
    becomes the source of at most `max_per_scan` pairs with earlier candidates picked evenly along
    their distance ranking: the nearest first, then farther ones up to the farthest, so a few pairs
    per scan span high to low overlap (max_per_scan=1 keeps only the nearest).
    """
    positions = np.asarray(poses)[:, :3, 3]
    times = np.asarray(times, dtype=float)
    if len(times) != len(positions):
        raise ValueError(f"got {len(positions)} poses but {len(times)} times")
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    candidates = cKDTree(positions).query_pairs(radius, output_type="ndarray")
    if len(candidates) == 0:
        return []
    early, late = candidates.min(axis=1), candidates.max(axis=1)
    keep = (times[late] - times[early] >= min_time_gap) & (travelled[late] - travelled[early] >= min_travel)
    early, late = early[keep], late[keep]
    distance = np.linalg.norm(positions[late] - positions[early], axis=1)
    order = np.lexsort((early, distance, late))  # by query scan, then distance (ties: earlier scan)
    early, late = early[order], late[order]
    pairs = []
    for group in np.split(np.arange(len(late)), np.flatnonzero(np.diff(late)) + 1):
        if len(group) == 0:
            continue
        picks = np.unique(np.round(np.linspace(0, len(group) - 1, min(max_per_scan, len(group)))).astype(int))
        for k in group[picks]:
            j, i = int(late[k]), int(early[k])
            pairs.append(ScanPair(j, i, relative_transform(poses, j, i), kind="loop"))
    return pairs


def refine_ground_truth(
    source_xyz: np.ndarray,
    target_xyz: np.ndarray,
    T_init: np.ndarray,
    max_distance: float = 0.6,
    method: str = "point_to_plane",
    normal_radius: float = 1.0,
    max_iterations: int = 60,
    min_fitness: float = 0.05,
) -> np.ndarray:
    """Refine a ground-truth T_target_source with Open3D ICP started at T_init (tight threshold).

    The paper (after FCGF/D3Feat) refines KITTI's GPS/IMU poses this way. If ICP ends with fewer
    than `min_fitness` of the source points matched, T_init is kept and a warning is raised.
    """
    try:
        import open3d as o3d
    except ImportError as error:  # pragma: no cover - the venv ships open3d-cpu
        raise ImportError("ICP refinement needs Open3D: pip install open3d-cpu") from error
    if method not in ("point_to_point", "point_to_plane"):
        raise ValueError(f"method must be 'point_to_point' or 'point_to_plane', got {method!r}")
    reg = o3d.pipelines.registration
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(source_xyz, dtype=float)[:, :3]))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(target_xyz, dtype=float)[:, :3]))
    if method == "point_to_plane":
        target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=30))
        estimation = reg.TransformationEstimationPointToPlane()
    else:
        estimation = reg.TransformationEstimationPointToPoint()
    criteria = reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=max_iterations)
    result = reg.registration_icp(source, target, max_distance, np.asarray(T_init, dtype=float), estimation, criteria)
    if result.fitness < min_fitness:
        warnings.warn(
            f"ICP refinement matched only {result.fitness:.1%} of the source points; keeping the initial ground truth",
            RuntimeWarning,
            stacklevel=2,
        )
        return np.array(T_init, dtype=float)
    return np.array(result.transformation)


def label_pairs(
    pairs: Iterable[ScanPair],
    scans: VoxelizedScans,
    min_overlap: float | None = 0.1,
    refine: bool = False,
    tolerance: float | None = None,
    progress: bool = True,
) -> list[ScanPair]:
    """Attach overlap and bucket to each pair; ICP-refine first if asked; drop pairs < min_overlap.

    `min_overlap=None` keeps every pair (those below 10% get the bucket '<10').
    """
    pairs = list(pairs)
    labelled = []
    for pair in tqdm(pairs, desc="labelling pairs", unit="pair", disable=None if progress else True):
        T = pair.T_target_source
        if refine:
            T = refine_ground_truth(
                scans.points(pair.source), scans.points(pair.target), T, max_distance=2 * scans.voxel_size
            )
        overlap = scans.overlap(pair.source, pair.target, T, tolerance)
        if min_overlap is None or overlap >= min_overlap:
            labelled.append(pair.labelled(overlap, T))
    return labelled
