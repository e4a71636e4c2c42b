"""Rigid transforms as 4x4 float64 matrices.

Naming follows the frame-explicit convention `T_target_source`: it maps points expressed in the
source frame into the target frame, so `T_a_c = T_a_b @ T_b_c`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def make_transform(rotation: np.ndarray | None = None, translation: np.ndarray | None = None) -> np.ndarray:
    """Build a 4x4 transform from a 3x3 rotation and a 3-vector (identity parts where omitted)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    if translation is not None:
        T[:3, 3] = translation
    return T


def transform_points(T_target_source: np.ndarray, points_source: np.ndarray) -> np.ndarray:
    """Map an (N, 3) array of source-frame points into the target frame."""
    return points_source @ T_target_source[:3, :3].T + T_target_source[:3, 3]


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform, using R^T rather than a general matrix inverse."""
    R, t = T[:3, :3], T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def orthonormalized(T: np.ndarray) -> np.ndarray:
    """T (4, 4) or (K, 4, 4) with each rotation replaced by the nearest rotation matrix. A transform composed
    from others is off by round-off; moving poses by corrections built from such poses lets that grow
    exponentially (a pose graph's tail, corrected edge after edge), unless each result is projected back."""
    T = np.array(T, dtype=np.float64)
    T[..., :3, :3] = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_matrix().reshape(T[..., :3, :3].shape)
    return T


def from_xyz_rpy(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Transform from a translation and intrinsic roll-pitch-yaw angles (radians, Z-Y-X order)."""
    rotation = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    return make_transform(rotation, np.array([x, y, z], dtype=float))


def yaw_of(T: np.ndarray) -> float:
    """Heading angle (radians) of the x axis of a transform, projected on the ground plane."""
    return float(np.arctan2(T[1, 0], T[0, 0]))


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees, robust to round-off outside [-1, 1]."""
    cos_angle = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos_angle)))


def to_quaternion_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, as ROS messages order it."""
    return Rotation.from_matrix(R).as_quat()


def from_quaternion_xyzw(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion in (x, y, z, w) order; normalises the input."""
    return Rotation.from_quat(q).as_matrix()


def from_quaternion_translation(quaternion_xyzw, translation) -> np.ndarray:
    """Transform of an (x, y, z, w) quaternion, normalised here, and a translation: the two parts of a
    ROS Pose or Transform. Raises ValueError for a zero or non-finite quaternion or translation."""
    quaternion = np.asarray(quaternion_xyzw, dtype=np.float64)
    offset = np.asarray(translation, dtype=np.float64)
    norm = np.linalg.norm(quaternion)
    if not (np.isfinite(norm) and norm > 1e-9 and np.isfinite(offset).all()):
        raise ValueError(f"invalid rotation {quaternion} or translation {offset}")
    return make_transform(from_quaternion_xyzw(quaternion / norm), offset)


def to_quaternion_translation(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit (x, y, z, w) quaternion and translation of a transform, the parts of a ROS Pose or Transform."""
    return to_quaternion_xyzw(T[:3, :3]), np.array(T[:3, 3], dtype=np.float64)


def interpolate_transform(T_a: np.ndarray, T_b: np.ndarray, alpha: float | np.ndarray) -> np.ndarray:
    """Pose a fraction `alpha` of the way from T_a (alpha=0) to T_b (alpha=1): slerp on rotation,
    linear on translation. A float gives one 4x4, an array of K fractions (K, 4, 4) poses."""
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T_a[:3, :3], T_b[:3, :3]])))
    alpha = np.asarray(alpha, dtype=np.float64)
    T = np.tile(np.eye(4), (*alpha.shape, 1, 1))
    T[..., :3, :3] = slerp(alpha).as_matrix()
    T[..., :3, 3] = (1.0 - alpha)[..., None] * T_a[:3, 3] + alpha[..., None] * T_b[:3, 3]
    return T


def scale_motion(delta: np.ndarray, factor: float) -> np.ndarray:
    """The motion `delta` (4x4) continued at the same velocity for `factor` times its duration: rotation vector
    and translation scaled (constant velocity; exact for a straight drive or a steady turn's rotation)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(factor * Rotation.from_matrix(delta[:3, :3]).as_rotvec()).as_matrix()
    T[:3, 3] = factor * delta[:3, 3]
    return T


def random_yaw_transform(
    rng: np.random.Generator, max_yaw: float = np.pi, max_tilt: float = 0.0, max_translation: float = 0.0
) -> np.ndarray:
    """A random ground-vehicle transform: any yaw up to max_yaw, small roll/pitch, planar offset."""
    yaw = rng.uniform(-max_yaw, max_yaw)
    roll, pitch = rng.uniform(-max_tilt, max_tilt, size=2)
    tx, ty = rng.uniform(-max_translation, max_translation, size=2)
    return from_xyz_rpy(tx, ty, 0.0, roll, pitch, yaw)
