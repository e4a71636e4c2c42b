"""Pairwise registration: PREDATOR and classical baselines behind one API.

    from predator_ros.registration import PredatorRegistration
    result = PredatorRegistration().register(source_xyz, target_xyz)   # shipped weights
    result.T_target_source, result.fitness, result.timings

Every method has `register(source, target, init=None) -> RegistrationResult`.
"""

from predator_ros.registration.classical import FpfhRansac, Gicp, IcpPointToPlane
from predator_ros.registration.config import REFINEMENTS, SAMPLING_MODES, RegistrationConfig
from predator_ros.registration.predator import DEFAULT_WEIGHTS, PredatorRegistration, WeightsNotFoundError
from predator_ros.registration.result import STAGES, RegistrationResult
from predator_ros.registration.validation import RegistrationInputError

# The registration methods by name: the one vocabulary of the node's verification.method, the replay's
# --method/--compare and the benchmarks' --methods.
METHODS = {"predator": PredatorRegistration, "fpfh_ransac": FpfhRansac, "icp": IcpPointToPlane, "gicp": Gicp}
LOCAL_METHODS = ("icp", "gicp")  # refinement only: they start from the initial guess


def register(source, target, method: str = "predator", init=None, **options) -> RegistrationResult:
    """One-off registration with `method` in METHODS; `options` go to its constructor
    (config=..., and for 'predator' model=/weights=/device=). Builds the method on every call,
    so keep an instance (e.g. a PredatorRegistration) for repeated use."""
    if method not in METHODS:
        raise ValueError(f"unknown registration method {method!r}; choose from {sorted(METHODS)}")
    return METHODS[method](**options).register(source, target, init=init)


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
    "register",
]
