"""Pairwise registration: PREDATOR and classical baselines behind one API.

    from predator_ros.registration import PredatorRegistration
    result = PredatorRegistration().register(source_xyz, target_xyz)   # shipped weights
    result.T_target_source, result.fitness, result.timings

Every method has `register(source, target, init_T_target_source=None) -> RegistrationResult`: the
initial guess, like every transform here, is named by its frames (T_target_source maps source points
into the target frame).
"""

from pathlib import Path

from predator_ros.registration.classical import FpfhRansac, Gicp, IcpPointToPlane
from predator_ros.registration.config import REFINEMENTS, SAMPLING_MODES, RegistrationConfig
from predator_ros.registration.predator import (
    DEFAULT_WEIGHTS,
    PredatorRegistration,
    WeightsNotFoundError,
    checked_device,
)
from predator_ros.registration.result import STAGES, RegistrationResult
from predator_ros.registration.validation import RegistrationInputError

# The registration methods by name: the one vocabulary of the node's verification.method, the replay's
# --method/--compare and the benchmarks' --methods.
METHODS = {"predator": PredatorRegistration, "fpfh_ransac": FpfhRansac, "icp": IcpPointToPlane, "gicp": Gicp}
LOCAL_METHODS = ("icp", "gicp")  # refinement only: they start from the initial guess


def build(method: str, weights: str | Path | None = None, device: str | None = None):
    """The registration `method` of METHODS, built once: PREDATOR loads `weights` (default: the shipped ones)
    onto `device`; the classical methods take neither. Raises ValueError for an unknown method or a device
    torch cannot use, WeightsNotFoundError when the PREDATOR checkpoint is missing."""
    if method not in METHODS:
        raise ValueError(f"unknown verification method {method!r}; choose one of {', '.join(METHODS)}")
    if method == "predator":
        return PredatorRegistration(weights=weights or None, device=checked_device(device) if device else None)
    return METHODS[method]()


def register(source, target, method: str = "predator", init_T_target_source=None, **options) -> RegistrationResult:
    """One-off registration with `method` in METHODS; `options` go to its constructor
    (config=..., and for 'predator' model=/weights=/device=). Builds the method on every call,
    so keep an instance (e.g. a PredatorRegistration) for repeated use."""
    if method not in METHODS:
        raise ValueError(f"unknown registration method {method!r}; choose from {sorted(METHODS)}")
    return METHODS[method](**options).register(source, target, init_T_target_source=init_T_target_source)


__all__ = [
    "DEFAULT_WEIGHTS",
    "LOCAL_METHODS",
    "METHODS",
    "REFINEMENTS",
    "SAMPLING_MODES",
    "STAGES",
    "FpfhRansac",
    "Gicp",
    "IcpPointToPlane",
    "PredatorRegistration",
    "RegistrationConfig",
    "RegistrationInputError",
    "RegistrationResult",
    "WeightsNotFoundError",
    "build",
    "register",
]
