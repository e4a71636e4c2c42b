"""Typed training configuration (config/train_cpu_lean.yaml); every section is a config model."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from predator_ros.config import ConfigModel
from predator_ros.model import ModelConfig
from predator_ros.training.augment import AugmentConfig

OPTIMIZERS = ("sgd", "adam")
MODULES = ("encoder", "bottle", "gnn", "attention", "decoder")  # PredatorModel's parts, input to output
MODEL_PRESETS = ("cpu_lean", "kitti_paper")
PAIR_ORIGINS = ("mined", "drive")  # training.dataset.PairRef.origin
PairOrigin = Literal[PAIR_ORIGINS]


class OptimizerConfig(ConfigModel):
    """Appendix "Implementation and training" (odometryKITTI): SGD, batch size 1 pair, lr x 0.95 per epoch."""

    name: Literal[OPTIMIZERS] = Field("sgd", description="'sgd' (the paper) or 'adam'")
    learning_rate: float = Field(0.05, gt=0.0, description="Initial learning rate")
    momentum: float = Field(0.98, ge=0.0, le=1.0, description="SGD momentum; Adam uses beta1 = momentum if < 1")
    weight_decay: float = Field(1e-6, ge=0.0, description="L2 weight decay")
    lr_decay_per_epoch: float = Field(0.95, gt=0.0, le=1.0, description="lr x this after every epoch (paper: 0.95)")
    warmup_steps: int = Field(
        0, ge=0, description=("Linear warm-up from 0 over this many steps (batch size 1 is noisy)")
    )
    grad_clip: float = Field(0.0, ge=0.0, description="Clip the gradient norm at this; 0 = off")


class ValidationConfig(ConfigModel):
    """Registration uses the RegistrationConfig defaults (what ships), not settings of its own."""

    pairs: int = Field(40, ge=0, description="Fixed, bucket-stratified subset of the val split; 0 = no validation")
    pair_origins: list[PairOrigin] = Field(["mined", "drive"], min_length=1, description="Pairs validated on")
    every_minutes: float = Field(
        50.0, ge=0.0, description=("Also validate mid-epoch after this much training time; 0 = epoch ends only")
    )


class TrainConfig(ConfigModel):
    name: str = Field("cpu_lean", description="Name of the run")
    model_preset: Literal[MODEL_PRESETS] = Field("cpu_lean", description="ModelConfig.<preset>()")
    model_overrides: dict[str, Any] = Field(
        {}, description=("ModelConfig fields merged into the preset, e.g. {loss: {num_samples: 256}}")
    )
    init_weights: str | None = Field(
        None,
        description=(
            "Fresh run: start from this model checkpoint (its network, model_overrides merged in) instead of "
            "the preset; neighbour limits are then the checkpoint's"
        ),
    )
    l2_sp: float = Field(
        0.0,
        ge=0.0,
        description=(
            "L2-SP: adds l2_sp * sum((w - w0)^2) over the trained parameters to the loss, w0 = init_weights, so a "
            "fine-tuning stays near its start (keeps what it did well elsewhere); 0 = off. Needs init_weights"
        ),
    )
    calibrate_scans: int = Field(
        24, ge=0, description=("Fresh run: calibrate neighbour limits on this many training scans; 0 = the preset's")
    )
    data_spec: str = Field("config/training_data.yaml", description="The DataSpec file")
    data_root: str | None = Field(None, description="Root of the generated data; None: the spec's root")
    train_split: str = Field("train", description="Split trained on")
    val_split: str = Field("val", description="Split validated on")
    pair_origins: list[PairOrigin] = Field(
        ["mined", "drive"],
        min_length=1,
        description=(
            "Pairs trained on: 'mined' (10 m neighbours and revisits), 'drive' (the data spec's low-overlap pairs "
            "along the drive); validation takes validation.pair_origins"
        ),
    )
    bucket_weights: dict[str, float] = Field(
        {}, description=('Sampling weight per overlap bucket, e.g. {"10-30": 0.4, "30-60": 0.35, ">60": 0.25}')
    )
    sequence_shares: dict[str, float] = Field(
        {},
        description=(
            "Share of the sampled pairs per named training sequence (bucket_weights within each); the other "
            "sequences share the rest. adapt gives its rehearsal drives theirs this way"
        ),
    )
    augment: AugmentConfig = AugmentConfig()
    optimizer: OptimizerConfig = OptimizerConfig()
    validation: ValidationConfig = ValidationConfig()
    switch_window: int = Field(
        20,
        ge=1,
        description=(
            "Matchability loss on once the mean matched fraction of this many steps >= loss.matchability_switch"
        ),
    )
    epochs: int = Field(150, ge=1, description="Epochs to train")
    pairs_per_epoch: int = Field(
        500, ge=1, description=("An 'epoch' is this many sampled pairs (decay and validation cadence)")
    )
    checkpoint_minutes: float = Field(10.0, gt=0.0, description="Minutes between resumable checkpoints")
    run_dir: str = Field("runs/cpu_lean", description="Checkpoints and CSV logs go here")
    export_path: str = Field("runs/cpu_lean/best_model.pt", description="Best-so-far model-only checkpoint")
    freeze: list[Literal[MODULES]] = Field(
        [], description="PredatorModel parts kept as they are (e.g. [encoder]: train the overlap attention and decoder)"
    )
    threads: int = Field(
        1,
        ge=0,
        description=(
            "torch intra-op threads on CPU; 0 = torch's default. 1 leaves the second core to the thread that "
            "prepares the next step"
        ),
    )
    seed: int = Field(0, description="Seeds sampling, augmentation and initialisation")
    log_every: int = Field(10, ge=1, description="Steps between CSV rows of training metrics")

    def network_config(self, base: ModelConfig | None = None) -> ModelConfig:
        """The preset (or `base`) with model_overrides merged in (a section's keys into that section)."""
        base = (base if base is not None else getattr(ModelConfig, self.model_preset)()).to_dict()
        for key, value in self.model_overrides.items():
            base[key] = {**base[key], **value} if isinstance(value, dict) else value
        return ModelConfig.from_dict(base)
