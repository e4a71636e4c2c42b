"""PREDATOR registration (paper Sec. 3-4): encode, overlap-attention match, score-guided sampling,
descriptor matching, a robust estimate on correspondences (RANSAC or ROBIN + GNC), optional ICP/GICP
refinement.

Two tiers: `register(source, target)` in one call, or `encode(cloud)` once per cloud (cache the
Encoded, e.g. per keyframe) and `register_encoded(a, b)` per candidate pair. Both run the same code:
for the same inputs and seed the correspondences and RANSAC pose are identical, the refined pose
equal up to round-off (Open3D's ICP sums in parallel). register_encoded is `match` (the network)
then `solve` (the back end); a benchmark can solve one Matched with many configs.

`init_T_target_source` is not used to estimate the pose: PREDATOR is a global method, and seeding it with a prior
would hide failures exactly where ICP fails. A given initial guess is validated and returned in
RegistrationResult.init_T_target_source, so callers (loop verification) can compare the estimate with their prior.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from predator_ros.registration.concurrency import run_both
from predator_ros.registration.config import RegistrationConfig
from predator_ros.registration.matching import match_features
from predator_ros.registration.pipeline import solve_correspondences
from predator_ros.registration.preprocess import as_open3d
from predator_ros.registration.result import RegistrationResult, empty_timings
from predator_ros.registration.sampling import sample_indices
from predator_ros.registration.timing import timed
from predator_ros.registration.validation import require_points, validate_cloud, validate_init

DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "predator_cpu_lean.pt"


class WeightsNotFoundError(FileNotFoundError):
    """The PREDATOR checkpoint to load does not exist."""


def checked_device(device: str) -> str:
    """`device` once torch can place a tensor there; else ValueError with torch's reason on one line (a bad
    string, CUDA on a CPU-only build, a missing GPU index, ...)."""
    import torch

    try:
        torch.empty(0, device=device)
    except Exception as error:  # noqa: BLE001 - torch raises RuntimeError, AssertionError, NotImplementedError
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise ValueError(f"verification.device {device!r} cannot be used here: {reason}") from None
    return device


def load_model(weights: str | Path | None = None, device=None):
    """PredatorModel from a checkpoint (DEFAULT_WEIGHTS when None), on `device` (default CPU)."""
    path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if not path.is_file():
        raise WeightsNotFoundError(
            f"PREDATOR weights not found at {path}. The shipped weights live at {DEFAULT_WEIGHTS}; "
            "train some with predator-ros train, pass weights=<checkpoint.pt>, "
            "or pass model=PredatorModel(...) to use an untrained model"
        )
    from predator_ros.model import load_checkpoint

    model, _ = load_checkpoint(path, map_location=device or "cpu")
    return model


def _numpy(values) -> np.ndarray:
    """A model output (torch tensor on any device, or array) as a numpy array."""
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    return np.asarray(values)


class PredatorRegistration:
    """PREDATOR registration with a fixed model and config; reuse one instance for many pairs.

    model: a PredatorModel to use as is (e.g. untrained, or just trained); otherwise the weights
    checkpoint (default DEFAULT_WEIGHTS) is loaded. device: torch device for the network
    ('cpu', 'cuda'); default: the model's own / CPU.
    """

    def __init__(
        self, model=None, config: RegistrationConfig | None = None, weights: str | Path | None = None, device=None
    ):
        if model is not None and weights is not None:
            raise ValueError("pass either model or weights, not both")
        if model is None:
            model = load_model(weights, device)
        elif device is not None:
            model = model.to(device)
        self.model = model.eval()
        self.config = config if config is not None else RegistrationConfig()

    @property
    def method(self) -> str:
        return f"predator/{self.config.sampling}"

    def encode(self, cloud, name: str = "cloud"):
        """Validate a raw (N, 3) cloud in metres and run the encoder. The Encoded is compacted
        (no neighbour lists) for caching, and valid for this PredatorRegistration's model only."""
        return self._encode(validate_cloud(cloud, name, self.config.min_points), name).compact()

    def encode_pair(self, source, target):
        """(Encoded source, Encoded target) of two raw clouds, as `encode` does, both at once (`run_both`)."""
        source = validate_cloud(source, "source", self.config.min_points)
        target = validate_cloud(target, "target", self.config.min_points)
        return tuple(encoded.compact() for encoded in self._encode_pair(source, target))

    def _encode_pair(self, source: np.ndarray, target: np.ndarray):
        return run_both(lambda: self._encode(source, "source"), lambda: self._encode(target, "target"))

    def _encode(self, points: np.ndarray, name: str):
        import torch

        from predator_ros.geometry.pyramid import clean_cloud

        cfg = self.model.cfg
        # Check the sizes the network will see before spending time on it.
        cropped = clean_cloud(points, cfg.max_range)
        require_points(len(cropped), self.config.min_points, name, f"within the model's {cfg.max_range} m range")
        pyramid = self.model.build_pyramid(cropped)
        require_points(len(pyramid.points[0]), self.config.min_points, name, f"after {cfg.voxel_size} m voxelisation")
        with torch.inference_mode():
            return self.model.encode(pyramid)

    def register(self, source, target, init_T_target_source=None) -> RegistrationResult:
        """T_target_source and the evidence for it, from two raw (N, 3) clouds in metres."""
        timings = empty_timings()
        with timed(timings, "total"):
            init = validate_init(init_T_target_source)
            with timed(timings, "preprocess"):
                source = validate_cloud(source, "source", self.config.min_points)
                target = validate_cloud(target, "target", self.config.min_points)
            with timed(timings, "encode"):
                encoded_source, encoded_target = self._encode_pair(source, target)
            return self._register(encoded_source, encoded_target, init, timings)

    def register_encoded(self, encoded_source, encoded_target, init_T_target_source=None) -> RegistrationResult:
        """Like register, from clouds already passed through `encode`."""
        timings = empty_timings()
        with timed(timings, "total"):
            return self._register(encoded_source, encoded_target, validate_init(init_T_target_source), timings)

    def _register(self, encoded_source, encoded_target, init, timings) -> RegistrationResult:
        with timed(timings, "match"):
            matched = self.match(encoded_source, encoded_target)
        return self.solve(matched, init, timings)

    def match(self, encoded_source, encoded_target) -> Matched:
        """The network half of register_encoded: overlap attention and decoder on two Encoded."""
        import torch

        with torch.inference_mode():
            output = self.model.match(encoded_source, encoded_target)
        source, target = output.source, output.target
        return Matched(
            _numpy(source.points),
            _numpy(target.points),
            _numpy(source.descriptors),
            _numpy(target.descriptors),
            {
                f"{cloud}_{score}": _numpy(getattr(side, score)).astype(np.float64)
                for cloud, side in (("source", source), ("target", target))
                for score in ("overlap", "matchability")
            },
        )

    def solve(self, matched: Matched, init_T_target_source=None, timings: dict | None = None) -> RegistrationResult:
        """The back-end half of register_encoded: sampling, descriptor matching, robust estimate and
        refinement with this PredatorRegistration's config. One Matched can be solved with several configs."""
        config, scores = self.config, matched.scores
        timings = empty_timings() if timings is None else timings
        rng = np.random.default_rng(config.seed)
        with timed(timings, "sample"):
            source_keep = sample_indices(
                len(matched.source_points),
                config.num_samples,
                config.sampling,
                rng,
                scores["source_overlap"] * scores["source_matchability"],
            )
            target_keep = sample_indices(
                len(matched.target_points),
                config.num_samples,
                config.sampling,
                rng,
                scores["target_overlap"] * scores["target_matchability"],
            )
        with timed(timings, "correspond"):
            pairs = match_features(
                matched.source_descriptors[source_keep], matched.target_descriptors[target_keep], config.mutual
            )
            correspondences = np.stack([source_keep[pairs[:, 0]], target_keep[pairs[:, 1]]], axis=1)
        return solve_correspondences(
            as_open3d(matched.source_points),
            as_open3d(matched.target_points),
            correspondences,
            config,
            timings,
            self.method,
            init_T_target_source=validate_init(init_T_target_source),
            **scores,
        )


@dataclass(frozen=True)
class Matched:
    """The network's output for one pair, as numpy: voxel points, descriptors and the per-point
    scores (source_overlap, source_matchability, target_overlap, target_matchability)."""

    source_points: np.ndarray
    target_points: np.ndarray
    source_descriptors: np.ndarray
    target_descriptors: np.ndarray
    scores: dict[str, np.ndarray]
