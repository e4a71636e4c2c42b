"""Parameters of the registration pipelines, as one typed config model loadable from YAML.

Distances are in metres and default to multiples of the KITTI voxel size V = 0.3 m used by the
paper (Tab. 6); scale them together if you change V.
"""

from __future__ import annotations

from typing import Literal, Self

from pydantic import Field, model_validator

from predator_ros.config import ConfigModel

SAMPLING_MODES = ("prob_om", "rand", "topk")
REFINEMENTS = ("none", "point_to_plane", "gicp")
ESTIMATORS = ("ransac", "robin_gnc")


class RegistrationConfig(ConfigModel):
    """Registration parameters shared by PREDATOR and the classical baselines.

    mutual and estimator were chosen by the back-end sweep on held-out pairs (docs/BENCHMARKS.md, 'Back-end
    sweep'): mutual matching had a higher inlier ratio than the union at every setting; robin_gnc was as good as or
    better than RANSAC everywhere, and faster. num_samples was raised from 2500 to 10000 on the drives of unseen
    style and sensor ('Sampled points on shifted data'): where the inlier ratio is low (rural, os128) 10000 samples
    registered 28 of 30 pairs at 10-30 % overlap and 2500 19, at no loss where it is high (07-09). Either estimator
    refits the pose on, and num_inliers counts, the correspondences within ransac_distance, so acceptance
    thresholds mean the same for both.
    """

    # Sampling and matching (PREDATOR Sec. 4, 'Interest point sampling')
    sampling: Literal[SAMPLING_MODES] = Field(
        "prob_om",
        description=(
            "Interest points: 'prob_om' draws points with probability proportional to overlap x matchability (the "
            "paper's default), 'rand' uniformly, 'topk' the highest scores (they cluster, see Fig. 6)"
        ),
    )
    num_samples: int = Field(10000, ge=3, description="Points drawn from each cloud (all when it has fewer)")
    mutual: bool = Field(
        True,
        description=(
            "Keep only mutual nearest neighbours in descriptor space; otherwise the union of both directions' "
            "nearest neighbours (more correspondences, more outliers)"
        ),
    )
    seed: int | None = Field(
        0,
        description=(
            "Seeds the sampler and Open3D's RANSAC so a call is reproducible; None: a fresh random draw each call"
        ),
    )
    # Robust estimate from the correspondences
    estimator: Literal[ESTIMATORS] = Field(
        "robin_gnc",
        description=(
            "'ransac' (Open3D RANSAC, the ransac_* settings) or 'robin_gnc' (KISS-Matcher's ROBIN max-clique "
            "pruning + GNC-TLS solver, deterministic, pip kiss-matcher)"
        ),
    )
    robin_noise_bound: float = Field(
        0.3,
        gt=0.0,
        description=(
            "Max-clique consistency and GNC noise bound of 'robin_gnc' (m); KISS-Matcher's own default is 1 V"
        ),
    )
    ransac_distance: float = Field(0.6, gt=0.0, description="Inlier threshold (m), 2 V")
    ransac_n: int = Field(3, ge=3, description="Correspondences per RANSAC hypothesis")
    ransac_max_iterations: int = Field(50_000, ge=1, description="RANSAC iterations at most (bounds the time)")
    ransac_confidence: float = Field(
        0.999, gt=0.0, lt=1.0, description=("Open3D >= 0.12 stops RANSAC early once this confidence is reached")
    )
    edge_length_check: float = Field(
        0.9,
        ge=0.0,
        le=1.0,
        description=("Prune hypotheses whose edge lengths disagree by more than this similarity; 0 disables"),
    )
    # Refinement from the estimate (or from init for ICP/GICP)
    refinement: Literal[REFINEMENTS] = Field(
        "point_to_plane", description=("'none', 'point_to_plane' (ICP) or 'gicp' (generalized ICP)")
    )
    refine_distance: float = Field(0.6, gt=0.0, description="Refinement correspondence distance (m)")
    refine_max_iterations: int = Field(30, ge=1, description="Refinement iterations at most")
    # Preprocessing (classical methods voxelise with voxel_size; PREDATOR uses its model's V)
    voxel_size: float = Field(0.3, gt=0.0, description="Voxel size of the classical methods (m)")
    normal_radius: float = Field(0.75, gt=0.0, description="Radius of normals and GICP covariances (m), 2.5 V")
    normal_max_nn: int = Field(30, ge=3, description="Neighbours of a normal at most")
    fpfh_radius: float = Field(
        3.0, gt=0.0, description=("FPFH support radius (m), 10 V (tuning in classical.FpfhRansac)")
    )
    fpfh_max_nn: int = Field(100, ge=10, description="Neighbours of an FPFH feature at most")
    min_points: int = Field(100, description="Fewest points a cloud may have, in the input and after voxelisation")

    @model_validator(mode="after")
    def _enough_points(self) -> Self:
        if self.min_points < self.ransac_n:
            raise ValueError(f"min_points ({self.min_points}) must be at least ransac_n ({self.ransac_n})")
        return self
