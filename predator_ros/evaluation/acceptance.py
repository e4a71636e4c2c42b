"""Scoring and calibration of the loop-acceptance thresholds on labelled verification signals: the
records `predator-ros calibrate-acceptance` collects (benchmarks/acceptance_calibration.py; the shipped
ones are docs/data/acceptance_calibration.json). A grid of thresholds is searched for the highest
recall at precision 1.0 (no false loop).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from predator_ros.mapping.acceptance import FROM_PRIOR, PRIOR_FREE, evidence_checks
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


def load_records(path: str | Path) -> list[dict]:
    """Records as `collect` made them, from a JSON file (missing values were written as null)."""
    records = json.loads(Path(path).read_text())["records"]
    return [{k: np.nan if v is None else v for k, v in record.items()} for record in records]


def _passes(record: dict, config: AcceptanceConfig) -> bool:
    """Whether a record's hypothesis passes `config`: the acceptance's own evidence checks (the odometry
    bounds are not applied: the records were collected with a path length that allows them)."""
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
