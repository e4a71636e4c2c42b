"""Deskewing swept scans: the geometry is exact under constant velocity, and the pipeline deskews each keyframe
that came with point times by the motion of the scan before, counting the scans it could not deskew."""

import numpy as np
import pytest
from registration_scene import street_scene
from scipy.spatial import cKDTree

from predator_ros.geometry.deskew import deskew
from predator_ros.geometry.transforms import from_xyz_rpy, interpolate_transform, invert, transform_points
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates

PERIOD = 0.1  # s, one sweep and one scan step
STEP = from_xyz_rpy(2.0, 0.1, 0.0, 0.0, 0.0, np.radians(3.0))  # 20 m/s turning at 30 deg/s, in the body frame
RANGE = 40.0


def swept_scan(
    world: np.ndarray, T_world_stamp: np.ndarray, seed: int, step: np.ndarray = STEP, stamp_at_end: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Points measured during a sweep of PERIOD that starts (or ends) at T_world_stamp, at the constant motion
    `step` per PERIOD, each in the sensor frame of its firing time, and those times (s from the stamp)."""
    local = transform_points(invert(T_world_stamp), world)
    local = local[np.linalg.norm(local[:, :2], axis=1) < RANGE]
    fraction = np.random.default_rng(seed).uniform(0.0, 1.0, len(local))
    T_start_firing = interpolate_transform(np.eye(4), step, fraction)
    T_stamp_firing = invert(step) @ T_start_firing if stamp_at_end else T_start_firing
    points = np.einsum("nji,nj->ni", T_stamp_firing[:, :3, :3], local - T_stamp_firing[:, :3, 3])
    return points, (fraction - stamp_at_end) * PERIOD


@pytest.fixture(scope="module")
def world():
    return street_scene(3, half_extent=60.0)


def test_deskew_undoes_a_constant_velocity_sweep(world):
    T_world_stamp = from_xyz_rpy(1.0, -2.0, 1.7, 0.0, 0.0, 0.4)
    points, times = swept_scan(world, T_world_stamp, seed=1)
    truth = transform_points(invert(T_world_stamp), world)
    truth = truth[np.linalg.norm(truth[:, :2], axis=1) < RANGE]
    assert np.median(np.linalg.norm(points - truth, axis=1)) > 0.5  # the sweep smears by up to 2 m
    np.testing.assert_allclose(deskew(points, times, np.eye(4), STEP, 0.0, PERIOD), truth, atol=1e-9)
    # A driver that stamps the end of the sweep: times are negative, the start pose is a step back.
    points, times = swept_scan(world, T_world_stamp, seed=2, stamp_at_end=True)
    assert times.max() <= 0.0 and np.median(np.linalg.norm(points - truth, axis=1)) > 0.5
    np.testing.assert_allclose(deskew(points, times, invert(STEP), np.eye(4), -PERIOD, 0.0), truth, atol=1e-9)


def _drive(world, pipeline, steps: list[np.ndarray], times_of=lambda times: times):
    """Scans swept along the given motions (one per scan period; the last one lasts through the last sweep)."""
    events, T_odom_base = [], np.eye(4)
    for k, step in enumerate(steps):
        points, times = swept_scan(world, T_odom_base, seed=k, step=step)
        events.append(pipeline.process_scan(k * PERIOD, points, T_odom_base, times_of(times)))
        T_odom_base = T_odom_base @ step
    return events


CONFIG = with_updates(MappingConfig(), {"keyframe.distance": 1.0, "keyframe.voxel_size": 0.1})


def test_keyframes_are_deskewed_with_the_motion_of_the_scan_before(world):
    pipeline = LoopClosurePipeline(CONFIG, verifier=None)
    events = _drive(world, pipeline, [STEP] * 5)
    # The first two scans have no two steps before them: smeared, they make no keyframe (a loop to a smeared
    # first keyframe was 1-2 m off); the first keyframe is the first scan that can be deskewed.
    assert [len(event.keyframes) for event in events] == [0, 0, 1, 1, 1]
    counts = pipeline.stats.as_dict()["counts"]
    assert (counts["no_motion_yet"], counts["deskewed"]) == (2, 3) and "not_deskewed" not in counts
    for k, keyframe in zip(range(2, 5), (keyframe for event in events for keyframe in event.keyframes)):
        truth = transform_points(invert(np.linalg.matrix_power(STEP, k)), world)
        smeared, _ = swept_scan(world, np.linalg.matrix_power(STEP, k), seed=k, step=STEP)
        assert np.median(cKDTree(truth).query(smeared)[0]) > 0.2  # what the keyframe would be without deskewing
        assert np.median(cKDTree(truth).query(keyframe.points)[0]) < 0.05, k
    assert pipeline.stats.as_dict()["timings"]["deskew"]["count"] == 3


def test_a_scan_swept_through_a_sudden_change_of_turn_rate_makes_no_keyframe(world):
    """A spin that stops: the step before says 300 deg/s, the sweep turns at 30; deskewing would smear it."""
    spin = from_xyz_rpy(0.5, 0.0, 0.0, 0.0, 0.0, np.radians(30.0))
    pipeline = LoopClosurePipeline(CONFIG, verifier=None)
    events = _drive(world, pipeline, [spin, spin, spin, STEP, STEP, STEP])
    counts = pipeline.stats.as_dict()["counts"]
    # Scans 0-1: no two steps yet; 2 and 3: spinning steadily so far (3 sweeps at STEP: no way to know yet);
    # 4: the rate changed from the step before, so it is no keyframe; 5: steady again.
    assert (counts["no_motion_yet"], counts["deskewed"], counts["turning"]) == (2, 3, 1)
    assert [len(event.keyframes) for event in events] == [0, 0, 1, 1, 0, 1]


def test_scans_without_usable_times_are_kept_as_they_are():
    world = street_scene(3, half_extent=60.0)
    pipeline = LoopClosurePipeline(CONFIG, verifier=None)
    events = _drive(world, pipeline, [STEP] * 4, times_of=lambda times: times * 20)  # over 1 s: not one sweep's
    assert [len(event.keyframes) for event in events] == [1, 1, 1, 1]
    assert pipeline.stats.as_dict()["counts"]["not_deskewed"] == 4
    events = _drive(world, LoopClosurePipeline(CONFIG, verifier=None), [STEP], times_of=lambda times: times[:-1])
    assert events[0].dropped == [(0.0, "bad_point_times")]
    plain = LoopClosurePipeline(CONFIG, verifier=None)
    _drive(world, plain, [STEP] * 2, times_of=lambda times: None)
    assert not {"deskewed", "not_deskewed", "no_motion_yet"} & set(plain.stats.as_dict()["counts"])
