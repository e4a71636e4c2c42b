"""Verification method by name -> what the mapping pipeline and the services need (ROS-free).

The node's `verification.method` and the replay's --compare pick one of METHODS here, so both verify
candidates the same way:
  predator     PREDATOR (global; each keyframe encoded once, cached, then register_encoded per pair)
  fpfh_ransac  FPFH + RANSAC (global, classical)
  icp, gicp    point-to-plane ICP / generalized ICP from the pipeline's loop-corrected odometry guess
The global methods come with ICP from the prior as their second hypothesis (acceptance.py).
ICP and GICP alone are judged as that hypothesis: no inlier checks, the odometry tolerance applies.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from predator_ros.mapping import Encoder, Verifier

METHODS = ("predator", "fpfh_ransac", "icp", "gicp")
LOCAL_METHODS = ("icp", "gicp")  # refinement only: they need the initial guess


@dataclass
class Verification:
    method: str
    registrar: Any  # register(source, target, init) -> RegistrationResult, for arbitrary clouds
    verifier: Verifier  # (source keyframe, target keyframe, init) -> RegistrationResult
    encoder: Encoder | None  # keyframe -> cached encoding (PREDATOR only)
    prior_verifier: Verifier | None  # ICP from the prior, the second hypothesis of a global method

    def pipeline_arguments(self) -> dict:
        """Keyword arguments of LoopClosurePipeline (and .load) for this method."""
        return {"verifier": self.verifier, "encoder": self.encoder, "prior_verifier": self.prior_verifier}


def build_verification(method: str, weights: str | Path | None = None, device: str | None = None) -> Verification:
    """The registrar of `method`; PREDATOR loads `weights` (default: the shipped ones) onto `device`.

    Raises ValueError for an unknown method and registration.WeightsNotFoundError when the
    PREDATOR checkpoint is missing (checked now, at startup, not at the first loop candidate).
    """
    from predator_ros import registration

    classes = {"fpfh_ransac": registration.FpfhRansac, "icp": registration.IcpPointToPlane,
               "gicp": registration.Gicp}
    if method not in METHODS:
        raise ValueError(f"unknown verification method {method!r}; choose one of {', '.join(METHODS)}")
    icp = registration.IcpPointToPlane()
    prior_verifier = None if method in LOCAL_METHODS else _keyframe_verifier(icp)
    if method == "predator":
        registrar = registration.Registrar(weights=weights or None, device=device or None)
        return Verification(method, registrar,
                            lambda source, target, init: registrar.register_encoded(source.encoding, target.encoding,
                                                                                    init),
                            lambda keyframe: registrar.encode(keyframe.points), prior_verifier)
    registrar = classes[method]()
    return Verification(method, registrar, _keyframe_verifier(registrar), None, prior_verifier)


def _keyframe_verifier(registrar) -> Verifier:
    return lambda source, target, init: registrar.register(source.points, target.points, init)
