"""Typed training configuration (config/train_cpu_lean.yaml); every section is a dataclass."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from predator_ros.model import ModelConfig
from predator_ros.training.augment import AugmentConfig

OPTIMIZERS = ("sgd", "adam")


@dataclass(frozen=True)
class OptimizerConfig:
    name: str = "sgd"  # 'sgd' (the paper) or 'adam'
    learning_rate: float = 0.05
    momentum: float = 0.98  # SGD momentum; Adam uses beta1 = momentum if < 1
    weight_decay: float = 1e-6
    lr_decay_per_epoch: float = 0.95  # lr x this after every epoch (paper: 0.95)
    warmup_steps: int = 0  # linear warm-up from 0 over this many steps (batch size 1 is noisy)
    grad_clip: float = 0.0  # clip the gradient norm at this; 0 = off

    def __post_init__(self):
        if self.name not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.name!r}")


@dataclass(frozen=True)
class ValidationConfig:
    pairs: int = 40  # fixed, bucket-stratified subset of the val split
    every_minutes: float = 50.0  # also validate mid-epoch after this much training time; 0 = epoch ends only
    # Registration uses the RegistrationConfig defaults (what ships), not settings of its own.


@dataclass
class TrainConfig:
    name: str = "cpu_lean"
    model_preset: str = "cpu_lean"  # ModelConfig.<preset>()
    model_overrides: dict = field(default_factory=dict)  # ModelConfig fields, e.g. {loss: {num_samples: 256}}
    calibrate_scans: int = 24  # fresh run: calibrate neighbour limits on this many training scans; 0 = preset
    data_spec: str = "config/training_data.yaml"
    data_root: str | None = None  # default: the spec's root
    train_split: str = "train"
    val_split: str = "val"
    include_drive_pairs: bool = True
    bucket_weights: dict = field(default_factory=dict)  # e.g. {"10-30": 0.4, "30-60": 0.35, ">60": 0.25}
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    switch_window: int = 20  # matchability loss on once the mean matched fraction of this many steps > switch
    epochs: int = 150
    pairs_per_epoch: int = 500  # an "epoch" is this many sampled pairs (decay + validation cadence)
    checkpoint_minutes: float = 10.0
    run_dir: str = "runs/cpu_lean"
    export_path: str = "runs/cpu_lean/best_model.pt"  # best-so-far model-only checkpoint
    threads: int = 2  # torch intra-op threads on CPU
    seed: int = 0
    log_every: int = 10  # steps between CSV rows of training metrics

    def model_config(self) -> ModelConfig:
        base = getattr(ModelConfig, self.model_preset)().to_dict()
        for key, value in self.model_overrides.items():
            base[key] = {**base[key], **value} if isinstance(value, dict) else value
        return ModelConfig.from_dict(base)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        if set(data) - known:
            raise ValueError(f"unknown training config keys {sorted(set(data) - known)}; known: {sorted(known)}")
        sections = {"augment": AugmentConfig, "optimizer": OptimizerConfig, "validation": ValidationConfig}
        for key, kind in sections.items():
            data[key] = kind(**(data.get(key) or {}))
        return cls(**data)

    @classmethod
    def from_yaml(cls, path: str | Path) -> "TrainConfig":
        return cls.from_dict(yaml.safe_load(Path(path).read_text()) or {})
