"""Calibration of the loop-acceptance thresholds: the labelled verification signals of held-out pairs and
hard negatives (`collect`), their scoring under a set of thresholds and the grid search for the highest
recall at precision 1.0 (no false loop). `predator-ros calibrate-acceptance`
(benchmarks/acceptance_calibration.py, whose docstring describes the data) runs it; the shipped records
are docs/data/acceptance_calibration.json.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.pairs import VoxelizedScans
from predator_ros.evaluation.registration import Clouds, select_pairs
from predator_ros.geometry.metrics import registration_success
from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.mapping.acceptance import FROM_PRIOR, PRIOR_FREE, evidence_checks, judge_hypothesis
from predator_ros.mapping.config import AcceptanceConfig

RECORDS = Path("docs/data/acceptance_calibration.json")  # the signals behind the shipped defaults
RECALL_SLACK = 0.03  # correct loops given up for margin
GRID = {
    "min_inliers": (15, 20, 25, 30, 35, 40, 50, 60),
    "min_inlier_ratio": (0.0, 0.01, 0.02, 0.03),
    "min_overlap_agreement": (0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55),
    "min_prior_support": (0, 10, 15, 20, 25, 30),
    "min_prior_agreement": (0.2, 0.25, 0.3, 0.35, 0.4, 0.45),
}


PERMISSIVE = AcceptanceConfig(
    min_overlap=0.0,
    min_inliers=0,
    min_inlier_ratio=0.0,
    min_overlap_agreement=0.0,
    min_prior_support=0,
    min_prior_agreement=0.0,
    min_fitness=0.0,
    max_rmse=100.0,
    max_translation_tolerance=10000.0,
    max_rotation_tolerance_deg=180.0,
    translation_drift=1.0,
    rotation_drift_deg=10.0,
)
PATH_LENGTH = 200.0  # m between the keyframes: the default drift tolerance then allows 10 m / 10 deg


def hard_negatives(root: str | Path, sequences, count: int, seed: int) -> list[tuple[str, int, str, int]]:
    """(sequence, index, sequence, index) pairs that show different places."""
    rng = np.random.default_rng(seed)
    negatives = []
    for sequence in sequences:  # nearby, no overlap
        kitti = KittiSequence(root, sequence)
        positions = kitti.poses[:, :3, 3]
        scans = VoxelizedScans(lambda i, k=kitti: k.scan(i)[:, :3], voxel_size=0.3)
        tries = 0
        while sum(n[0] == sequence for n in negatives) < count // (len(sequences) + 1) and tries < 2000:
            tries += 1
            i, j = sorted(rng.choice(len(positions), 2, replace=False))
            if not 20.0 <= np.linalg.norm(positions[i] - positions[j]) <= 80.0:
                continue
            if scans.overlap(j, i, invert(kitti.poses[i]) @ kitti.poses[j]) < 0.02:
                negatives.append((sequence, int(j), sequence, int(i)))
    lengths = {s: len(KittiSequence(root, s).poses) for s in sequences}
    while len(negatives) < count:  # different worlds
        a, b = rng.choice(list(sequences), 2, replace=False)
        negatives.append((str(a), int(rng.integers(lengths[a])), str(b), int(rng.integers(lengths[b]))))
    return negatives


def _prior(T_gt: np.ndarray, rng: np.random.Generator, bad: bool) -> np.ndarray:
    distance, angle = (rng.uniform(3.0, 15.0), rng.uniform(5.0, 25.0)) if bad else (0.3, 1.0)
    heading = rng.uniform(0, 2 * np.pi)
    error = from_xyz_rpy(
        distance * np.cos(heading), distance * np.sin(heading), 0.0, 0.0, 0.0, np.radians(angle) * rng.choice([-1, 1])
    )
    return T_gt @ error


def collect(
    root: str | Path, sequences, pairs_per_pool: int, negatives: int, seed: int = 0, weights=None, progress: bool = True
) -> list[dict]:
    """Signals of every hypothesis of every calibration pair, with its label."""
    from predator_ros.registration import IcpPointToPlane, PredatorRegistration

    registrar, icp = PredatorRegistration(weights=weights), IcpPointToPlane()
    clouds, rng = Clouds(root, cached=True), np.random.default_rng(seed)
    items = [
        (
            "positive",
            item.sequence,
            item.pair.source,
            item.sequence,
            item.pair.target,
            item.pair.T_target_source,
            item.groups[0],
        )
        for item in select_pairs(root, sequences, pairs_per_pool, seed)
    ]
    for a, i, b, j in hard_negatives(root, sequences, negatives, seed):
        items.append(("negative", a, i, b, j, None, "same drive, no overlap" if a == b else "another world"))
    records = []
    for kind, sequence_s, source_id, sequence_t, target_id, T_gt, group in tqdm(
        items, disable=not progress, desc="calibration pairs"
    ):
        source, target = clouds(sequence_s, source_id), clouds(sequence_t, target_id)
        global_result = registrar.register(source, target)
        truth = T_gt if T_gt is not None else np.eye(4)
        hypotheses = [(PRIOR_FREE, global_result, "")]
        for bad in (False, True):
            init = _prior(truth, rng, bad)
            hypotheses.append((FROM_PRIOR, icp.register(source, target, init), "bad prior" if bad else "good prior"))
        for name, result, prior in hypotheses:
            init = result.init_T_target_source if result.init_T_target_source is not None else truth
            decision = judge_hypothesis(name, result, global_result, init, PATH_LENGTH, PERMISSIVE)
            correct = T_gt is not None and bool(registration_success(result.T_target_source, T_gt))
            records.append(
                {
                    "kind": kind,
                    "group": group,
                    "hypothesis": name,
                    "prior": prior,
                    "correct": correct,
                    **{
                        k: decision.signals[k]
                        for k in (
                            "num_inliers",
                            "inlier_ratio",
                            "overlap_agreement",
                            "source_overlap",
                            "target_overlap",
                            "fitness",
                            "rmse",
                            "translation_deviation",
                            "rotation_deviation_deg",
                        )
                    },
                }
            )
    return records


def load_records(path: str | Path) -> list[dict]:
    """Records as `collect` made them, from a JSON file (missing values were written as null)."""
    records = json.loads(Path(path).read_text())["records"]
    return [{k: np.nan if v is None else v for k, v in record.items()} for record in records]


def _passes(record: dict, config: AcceptanceConfig) -> bool:
    """Whether a record's hypothesis passes `config`: the acceptance's own evidence checks (the odometry
    bounds are not applied: PATH_LENGTH allows them)."""
    return all(passed for _, passed, _ in evidence_checks(record, config, record["hypothesis"]))


def score(records: list[dict], config: AcceptanceConfig) -> dict:
    """Precision and recall of `config` per hypothesis (recall over the correct estimates of positives)."""
    result = {}
    for name in (PRIOR_FREE, FROM_PRIOR):
        mine = [r for r in records if r["hypothesis"] == name]
        accepted = [r for r in mine if _passes(r, config)]
        correct = [r for r in accepted if r["correct"]]
        possible = [r for r in mine if r["correct"]]
        result[name] = {
            "accepted": len(accepted),
            "correct": len(correct),
            "false": len(accepted) - len(correct),
            "precision": len(correct) / len(accepted) if accepted else float("nan"),
            "recall": len(correct) / len(possible) if possible else float("nan"),
            "registered": len(possible),
            "pairs": len(mine),
        }
    return result


def calibrate(records: list[dict], base: AcceptanceConfig | None = None) -> tuple[AcceptanceConfig, list[dict]]:
    """Thresholds of GRID with no false acceptance and, within RECALL_SLACK of the most correct loops, the
    strictest (highest grid positions added up: the widest margin to the negatives seen); and every grid
    point's scores (the precision/recall curve)."""
    base = base or AcceptanceConfig()
    curve, feasible = [], []
    for positions in itertools.product(*(range(len(values)) for values in GRID.values())):
        values = {name: GRID[name][i] for name, i in zip(GRID, positions)}
        scores = score(records, base.replace(**values))
        correct = sum(s["correct"] for s in scores.values())
        curve.append({**values, **{f"{n}_{k}": v for n, s in scores.items() for k, v in s.items()}})
        if sum(s["false"] for s in scores.values()) == 0:
            feasible.append((correct, sum(positions), values))
    if not feasible:
        raise ValueError("no threshold of the grid avoids every false acceptance; widen GRID")
    best = max(correct for correct, _, _ in feasible)
    _, _, values = max((f for f in feasible if f[0] >= (1 - RECALL_SLACK) * best), key=lambda f: (f[1], f[0]))
    return base.replace(**values), curve
