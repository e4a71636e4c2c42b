"""Training pairs from the prepared data root: pair lists per sequence and the voxelised scan caches.

Sampling is stateless: the pair of global step s is drawn from an RNG seeded with (seed, s), so a
resumed run draws exactly the pairs (and augmentations) it would have drawn without interruption.
Buckets can be re-weighted so the low-overlap regime is not drowned by the many easy 10 m pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from predator_ros.data.pair_io import load_pairs
from predator_ros.data.pairs import ScanPair
from predator_ros.training.augment import AugmentConfig, augment_pair
from predator_ros.training.config import PAIR_ORIGINS
from predator_ros.training.data_spec import DataSpec, cache_dir, pairs_path


@dataclass(frozen=True)
class PairRef:
    sequence: str
    pair: ScanPair
    origin: str  # 'mined' (10 m + loop pairs) or 'drive' (extra 10-40 m pairs)


@dataclass
class Sample:
    source: np.ndarray  # (N, 3) float32, source sensor frame (augmented)
    target: np.ndarray
    T_target_source: np.ndarray  # (4, 4) float64
    ref: PairRef


class PairDataset:
    def __init__(
        self, spec: DataSpec, split: str, root: str | Path | None = None, origins: Sequence[str] = PAIR_ORIGINS
    ):
        """The pairs of `split` whose origin (PairRef.origin) is one of `origins`."""
        self.root = Path(root or spec.root)
        self.spec = spec
        self.refs: list[PairRef] = []
        for seq in spec.sequences(split):
            mined = pairs_path(self.root, seq.sequence)
            if not mined.is_file():
                raise FileNotFoundError(
                    f"pair list {mined} missing: run predator-ros make-data --spec <spec> --splits {split}"
                )
            for origin in origins:
                pairs = load_pairs(pairs_path(self.root, seq.sequence, origin))
                self.refs += [PairRef(seq.sequence, p, origin) for p in pairs]
        if not self.refs:
            raise ValueError(f"split {split!r} has no pairs under {self.root}")

    def __len__(self) -> int:
        return len(self.refs)

    def buckets(self) -> np.ndarray:
        return np.array([r.pair.bucket for r in self.refs])

    def weights(
        self, bucket_weights: dict[str, float] | None, sequence_shares: dict[str, float] | None = None
    ) -> np.ndarray:
        """Sampling probability per pair: each named sequence gets its share of the draws and the others the
        rest; within each, every bucket its weight, spread evenly inside it."""
        sequences = np.array([r.sequence for r in self.refs])
        shares = dict(sequence_shares or {})
        unknown = sorted(set(shares) - set(sequences))
        if unknown or sum(shares.values()) > 1.0 + 1e-9:
            raise ValueError(f"sequence shares {shares}: unknown sequences {unknown} or a sum above 1")
        groups = [(sequences == name, share) for name, share in shares.items()]
        rest = ~np.isin(sequences, list(shares))
        if rest.any():
            groups.append((rest, 1.0 - sum(shares.values())))
        buckets, w = self.buckets(), np.zeros(len(self))
        for members, share in groups:
            w[members] = share * _bucket_weights(buckets[members], bucket_weights)
        if w.sum() == 0:
            raise ValueError(f"no pair falls into the weighted buckets {sorted(bucket_weights or {})}")
        return w / w.sum()

    def scan(self, sequence: str, index: int) -> np.ndarray:
        folder = cache_dir(self.root, sequence, self.spec.voxel_size, self.spec.max_range)
        return np.load(folder / f"{index:06d}.npy")

    def sample(
        self, index: int, augment: AugmentConfig | None = None, rng: np.random.Generator | None = None
    ) -> Sample:
        ref = self.refs[index]
        source, target = self.scan(ref.sequence, ref.pair.source), self.scan(ref.sequence, ref.pair.target)
        T = np.asarray(ref.pair.T_target_source, dtype=np.float64)
        if augment is not None:
            source, target, T = augment_pair(source, target, T, augment, rng or np.random.default_rng())
        return Sample(source, target, T, ref)


def _bucket_weights(buckets: np.ndarray, bucket_weights: dict[str, float] | None) -> np.ndarray:
    """Weights of these pairs (their buckets) summing to 1; all 0 when none is in a weighted bucket."""
    if not bucket_weights:
        return np.full(len(buckets), 1.0 / len(buckets))
    w = np.zeros(len(buckets))
    for bucket, share in bucket_weights.items():
        inside = buckets == bucket
        if inside.any():
            w[inside] = share / inside.sum()
    return w / w.sum() if w.sum() else w


def step_rng(seed: int, step: int, stream: int = 0) -> np.random.Generator:
    """The RNG of one training step (stream 0: pair + augmentation, 1: loss sampling)."""
    return np.random.default_rng([seed, step, stream])


def fixed_subset(dataset: PairDataset, count: int, seed: int = 0) -> list[int]:
    """A fixed, bucket-stratified subset of pair indices (validation), same for every call."""
    rng = np.random.default_rng([seed, 99])
    buckets = dataset.buckets()
    names = sorted(set(buckets))
    chosen: list[int] = []
    per_bucket = int(np.ceil(count / max(1, len(names))))
    for name in names:
        members = np.flatnonzero(buckets == name)
        chosen += rng.choice(members, size=min(per_bucket, len(members)), replace=False).tolist()
    rest = np.setdiff1d(np.arange(len(dataset)), chosen)
    if len(chosen) < count and len(rest):
        chosen += rng.choice(rest, size=min(count - len(chosen), len(rest)), replace=False).tolist()
    return sorted(chosen[:count]) if len(chosen) > count else sorted(chosen)
