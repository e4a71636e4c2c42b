"""Verification method by name -> what the mapping pipeline and the services need (ROS-free).

The node's `verification.method` and the replay's --method/--compare name one of registration.METHODS,
so both verify candidates the same way:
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
from predator_ros.registration import LOCAL_METHODS, METHODS, build  # noqa: F401 - the names, for the node and replay


@dataclass
class Verification:
    method: str
    registration: Any  # registration.build(method): register(source, target, init_T_target_source) for any clouds
    verifier: Verifier  # (source keyframe, target keyframe, init_T_target_source) -> RegistrationResult
    encoder: Encoder | None  # keyframe -> cached encoding (PREDATOR only)
    prior_verifier: Verifier | None  # ICP from the prior, the second hypothesis of a global method

    def pipeline_arguments(self) -> dict:
        """Keyword arguments of LoopClosurePipeline (and .load) for this method."""
        return {"verifier": self.verifier, "encoder": self.encoder, "prior_verifier": self.prior_verifier}


def build_verification(method: str, weights: str | Path | None = None, device: str | None = None) -> Verification:
    """The verification by `method`; PREDATOR loads `weights` (default: the shipped ones) onto `device`.

    Raises ValueError for an unknown method or a device torch cannot use, and registration.WeightsNotFoundError when the
    PREDATOR checkpoint is missing (checked now, at startup, not at the first loop candidate).
    """
    registration = build(method, weights, device)
    prior_verifier = None if method in LOCAL_METHODS else _keyframe_verifier(build("icp"))
    if method == "predator":
        return Verification(
            method,
            registration,
            lambda source, target, init_T_target_source: registration.register_encoded(
                source.encoding, target.encoding, init_T_target_source
            ),
            lambda keyframe: registration.encode(keyframe.points),
            prior_verifier,
        )
    return Verification(method, registration, _keyframe_verifier(registration), None, prior_verifier)


def _keyframe_verifier(registration) -> Verifier:
    return lambda source, target, init_T_target_source: registration.register(
        source.points, target.points, init_T_target_source
    )
