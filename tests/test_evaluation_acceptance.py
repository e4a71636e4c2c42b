"""The shipped acceptance thresholds are what the calibration picks from its stored signals.

The signals (docs/data/acceptance_calibration.json) come from `predator-ros calibrate-acceptance
--write-markdown docs/BENCHMARKS.md`: held-out pairs and hard negatives verified with the shipped weights.
"""

import itertools
from pathlib import Path

from predator_ros.evaluation.acceptance import GRID, RECORDS, calibrate, load_records, score
from predator_ros.mapping.config import AcceptanceConfig


def _records():
    return load_records(Path(__file__).resolve().parents[1] / RECORDS)


def test_defaults_are_the_calibrated_thresholds():
    chosen, curve = calibrate(_records())
    defaults = AcceptanceConfig()
    assert {name: getattr(chosen, name) for name in GRID} == {name: getattr(defaults, name) for name in GRID}
    assert len(curve) == len(list(itertools.product(*GRID.values())))  # every grid point scored


def test_calibrated_thresholds_accept_no_negative_and_most_positives():
    records = _records()
    scores = score(records, AcceptanceConfig())
    assert all(s["false"] == 0 for s in scores.values())
    assert scores["prior_free"]["recall"] > 0.85 and scores["from_prior"]["recall"] > 0.85
    # the hard negatives are in the data: nearby places of one drive and other worlds
    groups = {r["group"] for r in records if r["kind"] == "negative"}
    assert groups == {"same drive, no overlap", "another world"}
    # and the thresholds matter: with all of them at zero, false loops get through
    permissive = AcceptanceConfig(**{name: 0 for name in GRID})
    assert sum(s["false"] for s in score(records, permissive).values()) > 0
