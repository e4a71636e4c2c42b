"""`predator-ros adapt`'s settings: pseudo ground truth, held-out stretches and the fine-tuning run."""

from __future__ import annotations

from typing import Any

from pydantic import Field, model_validator

from predator_ros.config import ConfigModel
from predator_ros.training.augment import AugmentConfig
from predator_ros.training.config import OptimizerConfig, TrainConfig, ValidationConfig
from predator_ros.training.data_spec import DriveSpec, SequenceSpec


def _adapt_training() -> TrainConfig:
    """Fine-tuning of `predator-ros adapt`: the whole network from the given weights, Adam at a fifth of the
    from-scratch rate, weighted to the low-overlap pairs, held near the given weights by L2-SP (0.1: the
    measured setting, docs/BENCHMARKS.md "Adapt to an unseen sensor"); no validation of its own (adapt judges on
    held-out stretches). Data, run folder and starting weights are filled in by adapt."""
    return TrainConfig(
        name="adapt",
        l2_sp=0.1,
        bucket_weights={"10-30": 0.45, "30-60": 0.35, ">60": 0.2},
        pair_origins=["mined"],
        augment=AugmentConfig(relative_yaw_deg=30.0, max_points=12000),
        optimizer=OptimizerConfig(
            name="adam", learning_rate=2e-4, momentum=0.9, warmup_steps=20, grad_clip=10.0, lr_decay_per_epoch=0.95
        ),
        validation=ValidationConfig(pairs=0),
        epochs=1000,
        pairs_per_epoch=200,
        calibrate_scans=0,
        threads=1,
        log_every=5,
    )


def _shipped_sensor_drives() -> list[SequenceSpec]:
    """A drive of the sensor the shipped weights know best (64 beams; a style of their training data, a seed of
    none of its sequences)."""
    return [SequenceSpec(sequence="rehearsal_hdl64", seed=4701, style="suburb", lidar="hdl64", scans=200, revisits=0)]


class RehearsalConfig(ConfigModel):
    """Rehearsal: pairs of generated drives of the shipped sensors mixed into the fine-tuning, so that it keeps
    what the starting weights do on them. The package's own generator makes them (a user has no training data);
    once, into `folder`, reused by every later adapt run."""

    share: float = Field(
        0.5, ge=0.0, lt=1.0, description="Share of the fine-tuning's pairs drawn from the rehearsal drives; 0 = off"
    )
    drives: list[SequenceSpec] = Field(
        default_factory=_shipped_sensor_drives, description="The generated drives (make-data's sequence settings)"
    )
    pairs: DriveSpec = Field(
        DriveSpec(min_distance=5.0, max_distance=60.0, every=2, per_scan=2),
        description=(
            "Their pairs along the drive, to 60 m: the low-overlap ones that fine-tuning loses first (56 of 194 at "
            "10-30 % overlap; to 40 m: 13); the 10 m pairs come as make-data mines them"
        ),
    )
    folder: str | None = Field(
        None, description="Where the drives are generated and kept; None: $XDG_CACHE_HOME/predator_ros/rehearsal"
    )


class AdaptConfig(ConfigModel):
    """`predator-ros adapt`: pseudo ground truth from a drive, held-out stretches, fine-tuning (docs/TRAINING.md)."""

    scan_spacing_m: float = Field(1.0, gt=0.0, le=50.0, description="Keep one scan per this much travel (m)")
    voxel_size: float = Field(0.3, gt=0.0, description="Voxel of the kept scans (m), = the model's V")
    max_range: float = Field(60.0, gt=0.0, description="Range crop of the kept scans (m), = the model's")
    min_motion_m: float = Field(1.0, ge=0.0, description="A drive shorter than this does not move: an error")
    distance_bins: list[float] = Field(
        [5.0, 20.0, 30.0, 40.0],
        min_length=2,
        description=(
            "Edges of the distance bins (m): pairs along the path are drawn in each bin alike (the far ones are "
            "rarer by distance alone), and the held-out report is per bin"
        ),
    )
    pair_every: int = Field(3, ge=1, description="Pairs along the path start every this many kept scans, in each bin")
    pairs_per_scan: int = Field(1, ge=1, description="Pairs per starting scan and bin, random partners in the bin")
    loop_every: int = Field(4, ge=1, description="Revisit pairs: only those of every this-many-th kept scan")
    coarse_distance_m: float = Field(
        2.0, gt=0.0, description="ICP threshold of the first refinement stage (m): covers the odometry prior's error"
    )
    fine_distance_m: float = Field(0.6, gt=0.0, description="ICP threshold of the second stage (m), 2 V")
    min_fitness: float = Field(0.15, ge=0.0, le=1.0, description="Refined pair: source share within fine_distance_m")
    max_rmse_m: float = Field(
        0.4,
        gt=0.0,
        description=(
            "Refined pair: RMS point-to-point distance of those points at most (m); two samplings of one surface by "
            "sparse rings lie ~V apart, so well-aligned 16-beam pairs show 0.28-0.36 at V = 0.3"
        ),
    )
    max_correction_m: float = Field(3.0, gt=0.0, description="Refinement moves the prior by at most this (m)")
    max_correction_deg: float = Field(5.0, gt=0.0, description="... and turns it by at most this (deg)")
    check_offset_m: float = Field(
        1.0, ge=0.0, description="The check refinement starts this far from the prior (m, diagonally in x-y)"
    )
    check_yaw_deg: float = Field(3.0, ge=0.0, description="... and turned by this (deg)")
    max_disagreement_m: float = Field(0.1, gt=0.0, description="The two refinements agree within this (m)")
    max_disagreement_deg: float = Field(0.5, gt=0.0, description="... and within this (deg)")
    min_overlap: float = Field(0.1, ge=0.0, le=1.0, description="Pairs below this overlap (refined) are dropped")
    stretch_m: float = Field(80.0, gt=0.0, description="Path length of a stretch (m): the held-out unit")
    held_out_every: int = Field(5, ge=2, description="Every this-many-th stretch is held out, never trained on")
    eval_pairs_per_bin: int = Field(
        30, ge=1, description="Held-out pairs evaluated per distance bin at most (before and after)"
    )
    min_gain: float = Field(
        0.01,
        ge=0.0,
        description="Weights are written only when held-out recall + overlap AUC rose by at least this (recall not down)",
    )
    interpolation: float = Field(
        0.75,
        gt=0.0,
        le=1.0,
        description=(
            "The weights judged and written lie this share of the way from the starting weights to the fine-tuned "
            "ones (weight-space interpolation; 1 = the fine-tuned weights). 0.75 with rehearsal: +25 to +33 points "
            "at 30-40 m on the 8-beam drive, 0-3 (mean 1.3) of the shipped sensors' 70 pairs lost over three seeds; "
            'docs/BENCHMARKS.md "Rehearsal"'
        ),
    )
    rehearsal: RehearsalConfig = Field(default_factory=RehearsalConfig, description="Pairs of the shipped sensors")
    seed: int = Field(0, description="Seeds pair partners and the held-out subset")
    train: TrainConfig = Field(
        default_factory=_adapt_training, description="The fine-tuning run; keys given here change adapt's defaults"
    )

    @model_validator(mode="before")
    @classmethod
    def _train_over_adapt_defaults(cls, values: Any) -> Any:
        """A `train:` section changes the keys it names; the rest stay adapt's, not TrainConfig's."""
        if isinstance(values, dict) and isinstance(values.get("train"), dict):
            values = {**values, "train": _merged(_adapt_training().to_dict(), values["train"])}
        return values


def _merged(base: dict, changes: dict) -> dict:
    return {
        key: _merged(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
        for key, value in {**base, **changes}.items()
    }
