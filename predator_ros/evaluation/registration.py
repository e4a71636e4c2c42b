"""Pairwise registration evaluation on generated KITTI-format test sequences (issue 5, item 5): what
`predator-ros benchmark registration` (benchmarks/registration.py) and the acceptance calibration run.

Pairs come from the pair lists of predator-ros make-data: `pairs/<seq>.csv` holds
the KITTI 10 m protocol pairs and the loop pairs, `pairs/<seq>_drive.csv` the extra low-overlap
pairs along the drive. Groups reported: 'overlap <bucket>' (drive and loop pairs by overlap),
'kitti10m' and 'loop' (plus 'loop <bucket>'). Every method runs without refinement (global
methods: RANSAC alone) and then with a point-to-plane ICP from that pose, so one run gives both
rows; ICP and GICP start from identity and have only the refined row.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pair_io import load_pairs
from predator_ros.data.pairs import BUCKETS, ScanPair
from predator_ros.data.synthetic.lidar import sweep_times
from predator_ros.data.synthetic.sequence import is_swept
from predator_ros.data.synthetic.trajectory import SCAN_PERIOD
from predator_ros.geometry.deskew import deskew_by_last_step
from predator_ros.geometry.metrics import (
    feature_match_recall,
    inlier_ratio,
    registration_success,
    relative_rotation_error_deg,
    relative_translation_error,
)
from predator_ros.mapping.config import OdometryConfig, ScanConfig
from predator_ros.registration import (
    LOCAL_METHODS,
    METHODS,
    FpfhRansac,
    IcpPointToPlane,
    PredatorRegistration,
    RegistrationConfig,
)
from predator_ros.registration.config import ESTIMATORS

SWEEP_SAMPLES = (1000, 2500, 5000, 10000)
REPORTED_BUCKETS = BUCKETS[1:]  # pairs below 10 % overlap are not mined
LOW_OVERLAP = 0.2  # the 'overlap <20' group (issue 11 target: >= 40 % recall below 20 % overlap)
GENERATE_HINT = "generate it with: predator-ros make-data --spec config/training_data.yaml --splits test"


@dataclass(frozen=True)
class BenchmarkPair:
    sequence: str
    pair: ScanPair
    groups: tuple[str, ...]


def pair_groups(pair: ScanPair, from_drive_list: bool) -> tuple[str, ...]:
    """Report groups of a pair; the first names its pool, 'overlap <20' singles out the hardest of 10-30."""
    low = ("overlap <20",) if pair.overlap < LOW_OVERLAP else ()
    if pair.kind == "loop":
        return (f"overlap {pair.bucket}", *low, "loop", f"loop {pair.bucket}")
    return (f"overlap {pair.bucket}", *low) if from_drive_list else ("kitti10m",)


def select_pairs(
    root: str | Path, sequences, max_per_pool: int | None, seed: int, only_pools: Iterable[str] | None = None
) -> list[BenchmarkPair]:
    """Pairs of `sequences`, at most `max_per_pool` drawn (seeded) from each pool: KITTI 10 m
    pairs ('kitti10m'), loop pairs of each bucket ('loop 10-30', ...) and each overlap bucket of the
    drive pairs ('overlap 10-30', ...), over all sequences together; `only_pools` keeps those named,
    'name=N' caps that pool at N instead."""
    caps = None if only_pools is None else dict(_pool_cap(name, max_per_pool) for name in only_pools)
    root = Path(root)
    if not (root / "pairs").is_dir():
        raise FileNotFoundError(f"data root {root} has no pairs/ folder; {GENERATE_HINT}")
    pools: dict[str, list[BenchmarkPair]] = {}
    for sequence in sequences:
        for path, from_drive in (
            (root / "pairs" / f"{sequence}.csv", False),
            (root / "pairs" / f"{sequence}_drive.csv", True),
        ):
            if not path.is_file():
                raise FileNotFoundError(f"pair list {path} is missing; {GENERATE_HINT}")
            for pair in load_pairs(path):
                if pair.bucket not in REPORTED_BUCKETS:
                    continue
                item = BenchmarkPair(str(sequence), pair, pair_groups(pair, from_drive))
                pools.setdefault(item.groups[-1] if pair.kind == "loop" else item.groups[0], []).append(item)
    rng = np.random.default_rng(seed)
    chosen = []
    for name in sorted(pools):
        if caps is not None and name not in caps:
            continue
        pool, cap = pools[name], max_per_pool if caps is None else caps[name]
        if cap is not None and len(pool) > cap:
            pool = [pool[i] for i in sorted(rng.choice(len(pool), cap, replace=False))]
        chosen.extend(pool)
    return chosen


def _pool_cap(name: str, default: int | None) -> tuple[str, int | None]:
    pool, _, cap = name.partition("=")
    return pool, int(cap) if cap else default


class Clouds:
    """Scan i of a sequence as (N, 3) float64: the raw scan, or the cached voxelised cloud. With `deskew`, the
    raw scans of a swept synthetic sequence are deskewed as the node deskews clouds with point times
    (geometry/deskew.py, the scan config's defaults), the odometry being the ground truth."""

    def __init__(
        self,
        root: str | Path,
        cached: bool = False,
        voxel_size: float = 0.3,
        max_range: float = 60.0,
        deskew: bool = False,
    ):
        if cached and deskew:
            raise ValueError("deskewing needs the raw scans; the cached clouds are voxelised raw scans")
        self.root, self.cached, self.voxel_size, self.max_range = Path(root), cached, voxel_size, max_range
        self.deskew = deskew
        self._sequences: dict[str, KittiSequence] = {}
        self._swept: dict[str, bool] = {}  # sequence -> its scans were swept (synthetic.yaml)

    def __call__(self, sequence: str, index: int) -> np.ndarray:
        if self.cached:
            from predator_ros.training.data_spec import cache_dir
            from predator_ros.training.prepare import load_cached

            return load_cached(cache_dir(self.root, sequence, self.voxel_size, self.max_range), index).astype(
                np.float64
            )
        if sequence not in self._sequences:
            self._sequences[sequence] = KittiSequence(self.root, sequence)
            self._swept[sequence] = is_swept(self._sequences[sequence].directory)
        kitti = self._sequences[sequence]
        points = kitti.scan(index)[:, :3].astype(np.float64)
        if not (self.deskew and index >= 2 and self._swept[sequence]):
            return points
        last = slice(index - 2, index + 1)
        deskewed, _ = deskew_by_last_step(
            points,
            sweep_times(points, SCAN_PERIOD),
            list(kitti.poses[last]),
            list(kitti.times[last]),
            OdometryConfig().max_stamp_gap,
            ScanConfig().max_turn_error,
        )
        return points if deskewed is None else deskewed  # a scan smeared by a sudden turn (no keyframe in the node)


def build_method(name: str, weights=None, model=None, num_samples: int | None = None, seed: int = 0):
    """A registration method of registration.METHODS with the RegistrationConfig defaults (num_samples None:
    the default), refinement off (the benchmark refines separately)."""
    config = RegistrationConfig(refinement="none", seed=seed)
    if num_samples is not None:
        config = config.replace(num_samples=num_samples)
    if name == "predator":
        return (
            PredatorRegistration(model=model, config=config)
            if model is not None
            else PredatorRegistration(weights=weights, config=config)
        )
    if name == "fpfh_ransac":  # the classical baseline as named: all voxels, mutual matches, RANSAC
        return FpfhRansac(config.replace(mutual=True, estimator="ransac"))
    if name in LOCAL_METHODS:
        return METHODS[name](config)
    raise ValueError(f"unknown benchmark method {name!r}; choose from {', '.join(METHODS)}")


def _errors(T: np.ndarray, T_gt: np.ndarray) -> dict:
    return {
        "rte": relative_translation_error(T[:3, 3], T_gt[:3, 3]),
        "rre": relative_rotation_error_deg(T, T_gt),
        "success": bool(registration_success(T, T_gt)),
    }


def _inlier_ratio(result, T_gt: np.ndarray) -> float:
    c = result.correspondences
    return inlier_ratio(result.source_points[c[:, 0]], result.target_points[c[:, 1]], T_gt)


def evaluate_pair(name: str, method, source: np.ndarray, target: np.ndarray, T_gt: np.ndarray) -> dict:
    """One method on one pair: errors without and with ICP refinement, inlier ratio, timings (s)."""
    result = method.register(source, target)
    record = {"time_oneshot": result.timings["total"]}
    if name in LOCAL_METHODS:
        return {**record, "refined": _errors(result.T_target_source, T_gt), "time_refined": result.timings["total"]}
    record.update(
        ransac=_errors(result.T_target_source, T_gt),
        inlier_ratio=_inlier_ratio(result, T_gt),
        correspondences=len(result.correspondences),
    )
    refiner = IcpPointToPlane(method.config.replace(refinement="point_to_plane"))
    refined = refiner.register(result.source_points, result.target_points, init_T_target_source=result.T_target_source)
    record.update(
        refined=_errors(refined.T_target_source, T_gt), time_refined=record["time_oneshot"] + refined.timings["refine"]
    )
    if isinstance(method, PredatorRegistration):
        encoded = method.encode(source, "source"), method.encode(target, "target")
        start = time.perf_counter()
        again = method.register_encoded(*encoded)
        record["time_encoded"] = time.perf_counter() - start
        record["time_encoded_refined"] = record["time_encoded"] + refined.timings["refine"]
        record["encoded_matches_oneshot"] = bool(np.allclose(again.T_target_source, result.T_target_source, atol=1e-6))
    return record


def run_methods(pairs: list[BenchmarkPair], clouds: Clouds, methods: dict, progress: bool = True) -> list[dict]:
    """Per-pair records of every method in `methods` (name -> built method)."""
    records = []
    for item in tqdm(pairs, desc="pairs", unit="pair", disable=None if progress else True):
        p = item.pair
        source, target = clouds(item.sequence, p.source), clouds(item.sequence, p.target)
        for name, method in methods.items():
            record = evaluate_pair(name, method, source, target, p.T_target_source)
            records.append(
                {
                    "method": name,
                    "sequence": item.sequence,
                    "source": p.source,
                    "target": p.target,
                    "kind": p.kind,
                    "overlap": p.overlap,
                    "groups": list(item.groups),
                    **record,
                }
            )
    return records


@dataclass(frozen=True)
class BackEnd:
    """One back-end setting of the sweep: what RegistrationConfig fields it changes."""

    mutual: bool
    num_samples: int
    sampling: str
    estimator: str

    @property
    def label(self) -> tuple:
        return ("mutual" if self.mutual else "union", self.num_samples, self.sampling, self.estimator)


def back_end_grid(
    mutual=(True, False), samples=SWEEP_SAMPLES, sampling=("prob_om", "rand"), estimators=ESTIMATORS
) -> list[BackEnd]:
    return [BackEnd(m, n, mode, e) for m in mutual for n in samples for mode in sampling for e in estimators]


def run_sweep(
    pairs: list[BenchmarkPair],
    clouds: Clouds,
    models: dict,
    back_ends: list[BackEnd],
    seed: int = 0,
    progress: bool = True,
) -> list[dict]:
    """Back-end sweep without refinement. For each model (label -> PredatorModel) every pair is encoded
    and matched once by the network; each back end then solves the same network output.
    Times per pair: 'time_backend' (sample + correspond + robust estimate), 'time_encoded' (+ the network
    match, = register_encoded) and 'time_oneshot' (+ encoding both clouds, = register)."""
    records = []
    for weights, model in models.items():
        registrars = {
            b: PredatorRegistration(
                model=model,
                config=RegistrationConfig(
                    sampling=b.sampling,
                    num_samples=b.num_samples,
                    mutual=b.mutual,
                    estimator=b.estimator,
                    refinement="none",
                    seed=seed,
                ),
            )
            for b in back_ends
        }
        encoder = next(iter(registrars.values()))
        for item in tqdm(pairs, desc=f"sweep {weights}", unit="pair", disable=None if progress else True):
            p = item.pair
            # Encoded per pair, as `register` does (both clouds at once), so time_oneshot is register's.
            raw_source, raw_target = clouds(item.sequence, p.source), clouds(item.sequence, p.target)
            start = time.perf_counter()
            source, target = encoder.encode_pair(raw_source, raw_target)
            encode_s = time.perf_counter() - start
            start = time.perf_counter()
            matched = encoder.match(source, target)
            match_s = time.perf_counter() - start
            for back_end, registrar in registrars.items():
                result = registrar.solve(matched)
                backend_s = sum(result.timings[stage] for stage in ("sample", "correspond", "ransac"))
                records.append(
                    {
                        "setting": (weights, *back_end.label),
                        "groups": list(item.groups),
                        "sequence": item.sequence,
                        "source": p.source,
                        "target": p.target,
                        "overlap": p.overlap,
                        "ransac": _errors(result.T_target_source, p.T_target_source),
                        "inlier_ratio": _inlier_ratio(result, p.T_target_source),
                        "correspondences": len(result.correspondences),
                        "num_inliers": result.num_inliers,
                        "time_backend": backend_s,
                        "time_encoded": match_s + backend_s,
                        "time_oneshot": encode_s + match_s + backend_s,
                    }
                )
    return records


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def summarize(records: list[dict], key: str = "method") -> list[dict]:
    """One row per (record[key], group): recall, mean RTE/RRE on successes, IR, FMR, median times."""
    rows = []
    for label in dict.fromkeys(r[key] for r in records):
        mine = [r for r in records if r[key] == label]
        for group in sorted({g for r in mine for g in r["groups"]}, key=group_order):
            chosen = [r for r in mine if group in r["groups"]]
            row = {key: label, "group": group, "pairs": len(chosen)}
            for stage in ("ransac", "refined"):
                staged = [r[stage] for r in chosen if stage in r]
                ok = [s for s in staged if s["success"]]
                row[f"recall_{stage}"] = len(ok) / len(staged) if staged else None
                row[f"rte_{stage}"] = _mean([s["rte"] for s in ok])
                row[f"rre_{stage}"] = _mean([s["rre"] for s in ok])
            ratios = [r["inlier_ratio"] for r in chosen if "inlier_ratio" in r]
            row["inlier_ratio"] = _mean(ratios)
            row["feature_match_recall"] = feature_match_recall(ratios) if ratios else None
            for timing in ("time_oneshot", "time_refined", "time_encoded", "time_encoded_refined", "time_backend"):
                row[timing] = _median([r[timing] for r in chosen if timing in r])
            rows.append(row)
    return rows


def group_order(group: str) -> tuple:
    kind, _, bucket = group.partition(" ")
    position = BUCKETS.index(bucket) if bucket in BUCKETS else 1.5 if bucket == "<20" else -1  # <20 after 10-30
    return {"overlap": 0, "kitti10m": 1, "loop": 2}.get(kind, 3), position


def summarize_sweep(records: list[dict]) -> list[dict]:
    """summarize() per setting, plus an 'all' group per setting for the times over every pair."""
    return summarize([{**r, "groups": [*r["groups"], "all"]} for r in records], key="setting")


def load_weights(path: str | Path):
    """PredatorModel of a model-only checkpoint or of a full training state (e.g. train_state/cpu_lean/last.pt)."""
    from predator_ros.model import CheckpointError, load_checkpoint
    from predator_ros.training.state import load_state

    try:
        return load_checkpoint(path)[0]
    except CheckpointError:
        return load_state(path, "cpu")[0]
