"""Tiny generated training data shared by the tests/test_training_*.py files (a few seconds to build)."""

from __future__ import annotations

from pathlib import Path

import yaml

from predator_ros.training.config import TrainConfig
from predator_ros.training.data_spec import DataSpec
from predator_ros.training.prepare import prepare_sequence


def make_tiny_data(root: Path) -> Path:
    """One 16-beam sequence of 40 scans in a 2x2-block grid world; returns the spec path."""
    spec = {
        "root": str(root),
        "drive": {"min_distance": 8.0, "max_distance": 25.0, "every": 4, "per_scan": 1},
        "splits": {
            "train": [
                {"sequence": "00", "seed": 3, "style": "grid", "beams": 16, "scans": 40, "revisits": 0, "cells": [2, 2]}
            ]
        },
    }
    path = root / "spec.yaml"
    root.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(spec))
    data = DataSpec.from_yaml(path)
    prepare_sequence(root, data, data.sequences("train")[0], progress=False)
    return path


def tiny_train_config(spec_path: Path, run_dir: Path, **overrides) -> TrainConfig:
    values = {
        "name": "tiny",
        "data_spec": str(spec_path),
        "val_split": "train",
        "calibrate_scans": 3,
        "validation": {"pairs": 0},
        "pairs_per_epoch": 50,
        "epochs": 2,
        "run_dir": str(run_dir),
        "export_path": str(run_dir / "best.pt"),
        "log_every": 1,
        "threads": 1,
        "augment": {"max_points": 1500},
        "optimizer": {"name": "adam", "learning_rate": 1e-3},
    }
    values.update(overrides)
    return TrainConfig.from_dict(values)
