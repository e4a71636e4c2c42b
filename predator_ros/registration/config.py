"""Parameters of the registration pipelines, as one typed dataclass loadable from YAML.

Distances are in metres and default to multiples of the KITTI voxel size V = 0.3 m used by the
paper (Tab. 6); scale them together if you change V.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path

SAMPLING_MODES = ("prob_om", "rand", "topk")
REFINEMENTS = ("none", "point_to_plane", "gicp")
ESTIMATORS = ("ransac", "robin_gnc")


@dataclass(frozen=True)
class RegistrationConfig:
    """Registration parameters shared by PREDATOR and the classical baselines.

    Sampling and matching (PREDATOR Sec. 4, 'Interest point sampling'):
      sampling: 'prob_om' draws points with probability proportional to overlap x matchability
        (the paper's default), 'rand' uniformly, 'topk' the highest scores (clusters, see Fig. 6).
      num_samples: points drawn from each cloud, in [3, inf). Default 2500, chosen with mutual and
        robin_gnc by the back-end sweep on held-out pairs (docs/BENCHMARKS.md, 'Back-end sweep'):
        1000 lost 10-30 % recall with the shipped weights, 5000 gained nothing at twice the cost.
        (The paper's Tab. 1 peaks at 1000 on 3DMatch with RANSAC and its union matching.)
      mutual: keep only mutual nearest neighbours in descriptor space (default: a higher inlier
        ratio than the union at every setting of the sweep; with RANSAC 10-18 points more 10-30 %
        recall; robin_gnc on the union came close only at a higher cost); otherwise the union of both
        directions' nearest neighbours (more correspondences, more outliers).
      seed: seeds the sampler and Open3D's RANSAC so a call is reproducible; None = random.
    Robust estimate from the correspondences:
      estimator: 'ransac' (Open3D RANSAC, the ransac_* settings below) or 'robin_gnc' (default;
        KISS-Matcher's ROBIN max-clique pruning + GNC-TLS solver, deterministic, pip kiss-matcher;
        in the sweep as good as or better than RANSAC at every setting, and faster). Either way the
        pose is refitted on, and num_inliers counts, the correspondences within ransac_distance,
        so acceptance thresholds on num_inliers / inlier_ratio mean the same for both.
      robin_noise_bound: the max-clique consistency and GNC noise bound of 'robin_gnc', (0, inf) m;
        KISS-Matcher's own default is 1 V.
      ransac_distance: inlier threshold, (0, inf) m; 2 V.
      ransac_n: correspondences per hypothesis, >= 3.
      ransac_max_iterations, ransac_confidence: Open3D >= 0.12 stops early once `confidence`
        in (0, 1) is reached; max_iterations bounds the time.
      edge_length_check: prune hypotheses whose edge lengths disagree by more than this
        similarity in (0, 1]; 0 disables.
    Refinement from the RANSAC pose (or from init for ICP/GICP):
      refinement: 'none', 'point_to_plane' (ICP) or 'gicp' (generalized ICP).
      refine_distance: correspondence distance, (0, inf) m; refine_max_iterations >= 1.
    Preprocessing (classical methods voxelise with voxel_size; PREDATOR uses its model's V):
      voxel_size: (0, inf) m. normal_radius: normals/covariances radius, 2.5 V; normal_max_nn >= 3.
      fpfh_radius: FPFH support, 10 V (tuning in classical.FpfhRansac); fpfh_max_nn >= 10.
      min_points: fewest points a cloud may have after voxelisation, >= ransac_n.
    """

    sampling: str = "prob_om"
    num_samples: int = 2500
    mutual: bool = True
    seed: int | None = 0
    estimator: str = "robin_gnc"
    robin_noise_bound: float = 0.3
    ransac_distance: float = 0.6
    ransac_n: int = 3
    ransac_max_iterations: int = 50_000
    ransac_confidence: float = 0.999
    edge_length_check: float = 0.9
    refinement: str = "point_to_plane"
    refine_distance: float = 0.6
    refine_max_iterations: int = 30
    voxel_size: float = 0.3
    normal_radius: float = 0.75
    normal_max_nn: int = 30
    fpfh_radius: float = 3.0
    fpfh_max_nn: int = 100
    min_points: int = 100

    def __post_init__(self):
        checks = {
            "sampling": self.sampling in SAMPLING_MODES,
            "refinement": self.refinement in REFINEMENTS,
            "estimator": self.estimator in ESTIMATORS,
            "num_samples": self.num_samples >= 3,
            "ransac_n": self.ransac_n >= 3,
            "ransac_max_iterations": self.ransac_max_iterations >= 1,
            "ransac_confidence": 0.0 < self.ransac_confidence < 1.0,
            "edge_length_check": 0.0 <= self.edge_length_check <= 1.0,
            "refine_max_iterations": self.refine_max_iterations >= 1,
            "normal_max_nn": self.normal_max_nn >= 3,
            "fpfh_max_nn": self.fpfh_max_nn >= 10,
            "min_points": self.min_points >= self.ransac_n,
        }
        checks.update({name: getattr(self, name) > 0 for name in (
            "robin_noise_bound", "ransac_distance", "refine_distance", "voxel_size", "normal_radius", "fpfh_radius")})
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"RegistrationConfig: invalid {', '.join(f'{n}={getattr(self, n)!r}' for n in bad)}"
                             f" (see the RegistrationConfig docstring for ranges; sampling in "
                             f"{SAMPLING_MODES}, estimator in {ESTIMATORS}, refinement in {REFINEMENTS})")

    @classmethod
    def from_dict(cls, values: dict) -> "RegistrationConfig":
        """Build from a mapping; unknown keys are an error so typos do not pass silently."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"RegistrationConfig: unknown keys {unknown}; known: {sorted(known)}")
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | Path, section: str | None = None) -> "RegistrationConfig":
        """Load from a YAML file, optionally from one top-level `section` of it."""
        import yaml

        with open(path) as stream:
            values = yaml.safe_load(stream) or {}
        if section is not None:
            values = values.get(section) or {}
        return cls.from_dict(values)

    def to_dict(self) -> dict:
        return asdict(self)
