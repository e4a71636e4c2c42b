"""Verification method by name -> what the mapping pipeline and the services need (ROS-free).

The node's `verification.method` and the replay's --compare pick one of METHODS here, so both verify
candidates the same way:
  predator     PREDATOR (global; each keyframe encoded once, cached, then register_encoded per pair)
  fpfh_ransac  FPFH + RANSAC (global, classical)
  icp, gicp    point-to-plane ICP / generalized ICP from the pipeline's loop-corrected odometry guess
ICP and GICP have no RANSAC stage and report no inliers, so `mapping_config_for` turns the two
inlier checks off for them; every other acceptance check applies unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from predator_ros.mapping import Encoder, MappingConfig, Verifier, with_updates

METHODS = ("predator", "fpfh_ransac", "icp", "gicp")
LOCAL_METHODS = ("icp", "gicp")  # refinement only: they need the initial guess and have no inliers


@dataclass
class Verification:
    method: str
    registrar: Any  # register(source, target, init) -> RegistrationResult, for arbitrary clouds
    verifier: Verifier  # (source keyframe, target keyframe, init) -> RegistrationResult
    encoder: Encoder | None  # keyframe -> cached encoding (PREDATOR only)


def build_verification(method: str, weights: str | Path | None = None, device: str | None = None) -> Verification:
    """The registrar of `method`; PREDATOR loads `weights` (default: the shipped ones) onto `device`.

    Raises ValueError for an unknown method and registration.WeightsNotFoundError when the
    PREDATOR checkpoint is missing (checked now, at startup, not at the first loop candidate).
    """
    from predator_ros import registration

    if method == "predator":
        registrar = registration.Registrar(weights=weights or None, device=device or None)
        return Verification(method, registrar,
                            lambda source, target, init: registrar.register_encoded(source.encoding, target.encoding,
                                                                                    init),
                            lambda keyframe: registrar.encode(keyframe.points))
    classes = {"fpfh_ransac": registration.FpfhRansac, "icp": registration.IcpPointToPlane,
               "gicp": registration.Gicp}
    if method not in classes:
        raise ValueError(f"unknown verification method {method!r}; choose one of {', '.join(METHODS)}")
    registrar = classes[method]()
    return Verification(method, registrar,
                        lambda source, target, init: registrar.register(source.points, target.points, init), None)


def mapping_config_for(method: str, config: MappingConfig) -> MappingConfig:
    """`config` with the checks `method` cannot pass switched off (the inlier checks for ICP/GICP)."""
    if method in LOCAL_METHODS:
        return with_updates(config, {"acceptance.min_inliers": 0, "acceptance.min_inlier_ratio": 0.0})
    return config
