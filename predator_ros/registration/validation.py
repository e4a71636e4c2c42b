"""Input checks shared by every registration method, so bad clouds fail early and clearly.

A robotics pipeline must never hand garbage to Open3D (which may crash or silently return the
identity), so each public `register` call validates its clouds and initial guess first.
"""

from __future__ import annotations

import numpy as np


class RegistrationInputError(ValueError):
    """A point cloud or initial guess given to a registration method cannot be registered."""


def _real_array(value, name: str) -> np.ndarray:
    """`value` as a numpy array of real numbers; bool, complex, object and ragged input rejected."""
    try:
        array = np.asarray(value)
    except Exception as error:  # ragged nested lists and the like
        raise RegistrationInputError(f"{name}: cannot convert to an array ({error})") from error
    if array.dtype.kind not in "fiu":
        raise RegistrationInputError(f"{name}: expected real numbers, got dtype {array.dtype}")
    return array


def validate_cloud(points, name: str, min_points: int = 0) -> np.ndarray:
    """Return `points` as a finite (N, 3) float64 array of at least `min_points` rows, or raise
    RegistrationInputError. Accepts float32 (as decoded from PointCloud2), float64 and ints.
    """
    array = _real_array(points, name)
    if array.ndim != 2 or array.shape[1] != 3:
        raise RegistrationInputError(f"{name}: expected shape (N, 3), got {array.shape}")
    finite = np.isfinite(array).all(axis=1)
    if not finite.all():
        raise RegistrationInputError(
            f"{name}: {int((~finite).sum())} of {len(array)} points contain NaN or inf; "
            "drop invalid returns before registering"
        )
    require_points(len(array), min_points, name, "in the input")
    return array.astype(np.float64, copy=False)


def require_points(count: int, min_points: int, name: str, stage: str) -> None:
    """Raise if a cloud has fewer than `min_points` points at `stage` (e.g. 'after voxelisation')."""
    if count < min_points:
        raise RegistrationInputError(
            f"{name}: {count} points {stage}, need at least {min_points}; the cloud is empty or "
            "too sparse to register (lower min_points only if you know it is enough)"
        )


def validate_init(init) -> np.ndarray | None:
    """Return the initial guess as a 4x4 float64 rigid transform (None stays None)."""
    if init is None:
        return None
    T = _real_array(init, "init").astype(np.float64)
    if T.shape != (4, 4):
        raise RegistrationInputError(f"init_T_target_source: expected a 4x4 transform, got {T.shape}")
    if not np.isfinite(T).all():
        raise RegistrationInputError("init_T_target_source: contains NaN or inf")
    R = T[:3, :3]
    rigid = (
        np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]) and np.allclose(R.T @ R, np.eye(3), atol=1e-5) and np.linalg.det(R) > 0
    )
    if not rigid:
        raise RegistrationInputError(
            "init_T_target_source: not a rigid transform (rotation must be orthonormal with det +1, last row [0, 0, 0, 1])"
        )
    return T
