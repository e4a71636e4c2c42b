"""Augmentation keeps the pair's ground truth consistent and stays within the configured ranges."""

import numpy as np

from predator_ros.geometry.transforms import from_xyz_rpy, transform_points
from predator_ros.training.augment import AugmentConfig, augment_pair


def _pair(rng):
    target = rng.uniform(-30, 30, size=(2000, 3)).astype(np.float32)
    T = from_xyz_rpy(4.0, -2.0, 0.3, 0.01, -0.02, 0.7)
    source = transform_points(np.linalg.inv(T), target.astype(np.float64)).astype(np.float32)  # T maps source -> target
    return source, target, T


def test_corresponding_points_stay_corresponding():
    rng = np.random.default_rng(0)
    source, target, T = _pair(rng)
    cfg = AugmentConfig(jitter_sigma=0.0)
    for seed in range(5):
        s2, t2, T2 = augment_pair(source, target, T, cfg, np.random.default_rng(seed))
        # the i-th source and target points are the same world point before and after
        np.testing.assert_allclose(transform_points(T2, s2.astype(np.float64)), t2, atol=2e-4)
        assert not np.allclose(s2, source, atol=1e-2)  # something did change


def test_rotations_are_upright_and_scale_shared():
    rng = np.random.default_rng(1)
    source, target, T = _pair(rng)
    cfg = AugmentConfig(jitter_sigma=0.0, max_tilt_deg=3.0)
    yaws = []
    for seed in range(40):
        s2, _, _ = augment_pair(source, target, T, cfg, np.random.default_rng(seed))
        A, *_ = np.linalg.lstsq(source.astype(np.float64), s2.astype(np.float64), rcond=None)
        M = A.T  # s2 = M source = scale * R source
        scale = np.cbrt(np.linalg.det(M))
        assert 0.95 <= scale <= 1.05
        R = M / scale
        tilt = np.degrees(np.arccos(np.clip(R[2, 2], -1, 1)))  # angle of the rotated z axis from vertical
        assert tilt <= 3.0 * np.sqrt(2) + 1e-3
        yaws.append(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
    assert max(yaws) > 90 and min(yaws) < -90  # full-circle yaw is used


def test_jitter_subsample_and_disabled():
    rng = np.random.default_rng(2)
    source, target, T = _pair(rng)
    s2, t2, T2 = augment_pair(
        source,
        target,
        T,
        AugmentConfig(max_yaw_deg=0, max_tilt_deg=0, scale_min=1, scale_max=1, jitter_sigma=0.02, max_points=500),
        rng,
    )
    assert len(s2) == len(t2) == 500 and s2.dtype == np.float32
    np.testing.assert_allclose(T2, T, atol=1e-12)
    s3, t3, T3 = augment_pair(source, target, T, AugmentConfig(enabled=False), rng)
    assert s3 is source and t3 is target and np.array_equal(T3, T)


def test_a_shared_yaw_keeps_the_recorded_relative_yaw():
    rng = np.random.default_rng(2)
    source, target, T = _pair(rng)
    cfg = AugmentConfig(jitter_sigma=0.0, max_tilt_deg=0.0, relative_yaw_deg=30.0, scale_min=1.0, scale_max=1.0)
    recorded = np.degrees(np.arctan2(T[1, 0], T[0, 0]))
    turns = []
    for seed in range(20):
        s2, t2, T2 = augment_pair(source, target, T, cfg, np.random.default_rng(seed))
        np.testing.assert_allclose(transform_points(T2, s2.astype(np.float64)), t2, atol=2e-4)
        change = np.degrees(np.arctan2(T2[1, 0], T2[0, 0])) - recorded
        assert abs((change + 180) % 360 - 180) <= 30.0 + 1e-6  # the relative yaw moves by at most +-30 deg
        turns.append(np.degrees(np.arctan2(s2[0, 1], s2[0, 0]) - np.arctan2(source[0, 1], source[0, 0])))
    assert np.ptp((np.array(turns) + 180) % 360) > 180  # while each cloud still turns by any yaw
