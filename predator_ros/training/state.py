"""Full training checkpoints (model, optimiser, counters, RNG, switch state) for exact resume.

The model part uses the model's own config dict, so a run resumes with its frozen neighbour
limits. Written via a temporary file: a kill mid-write leaves the previous checkpoint intact.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import torch

from predator_ros.model import ModelConfig, PredatorModel

FORMAT = "predator_ros.training/1"


@dataclass
class Progress:
    step: int = 0  # optimiser steps done (= pairs seen)
    epoch: int = 0  # epochs completed
    matchability_enabled: bool = False
    matchability_step: int = -1  # step at which the matchability loss was switched on
    best_metric: float = float(
        "-inf"
    )  # validation registration recall of the best model (chosen on recall + overlap AUC)
    best_auc: float = float("-inf")
    best_step: int = -1
    train_seconds: float = 0.0  # wall time spent training + validating, summed over sessions
    last_validation_seconds: float = 0.0  # train_seconds at the last validation
    matched_history: list = field(default_factory=list)  # recent matched fractions (switch test)
    validation_pairs: list = field(default_factory=list)  # "sequence:source:target" that best_metric was measured on


def save_state(path: str | Path, model: PredatorModel, optimizer, progress: Progress, train_config: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "format": FORMAT,
        "model_config": model.cfg.to_dict(),
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer": optimizer.state_dict(),
        "progress": vars(progress).copy(),
        "train_config": train_config,
        "torch_rng": torch.get_rng_state(),
        "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }
    tmp = path.with_name(path.name + ".partial")
    torch.save(state, tmp)
    tmp.replace(path)


def load_state(path: str | Path, device) -> tuple[PredatorModel, dict, Progress, dict]:
    """(model on device, optimizer state dict, progress, train config dict)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no training checkpoint at {path}")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} training checkpoint (a model-only checkpoint cannot resume)")
    model = PredatorModel(ModelConfig.from_dict(state["model_config"]))
    model.load_state_dict(state["model"])
    torch.set_rng_state(state["torch_rng"])
    if state["cuda_rng"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda_rng"])
    known = {f.name for f in fields(Progress)}  # states written before best_auc replaced best_loss resume too
    progress = Progress(**{k: v for k, v in state["progress"].items() if k in known})
    return model.to(device), state["optimizer"], progress, state["train_config"]
