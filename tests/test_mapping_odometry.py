"""Scan-to-odometry matching (interpolation, holding, counted drops) and the KISS-ICP front end."""

import numpy as np
import pytest
from registration_scene import scan, street_scene

from predator_ros.geometry.transforms import from_xyz_rpy, interpolate_transform, invert, rotation_angle_deg
from predator_ros.mapping.config import OdometryConfig
from predator_ros.mapping.odometry import KissIcpOdometry, OdometryBuffer


def test_interpolation_is_slerp_plus_linear():
    T_a = from_xyz_rpy(0, 0, 0, 0, 0, 0)
    T_b = from_xyz_rpy(2, 4, 0, 0, 0, np.radians(90))
    T = interpolate_transform(T_a, T_b, 0.25)
    assert np.allclose(T[:3, 3], [0.5, 1.0, 0.0])
    assert np.allclose(T[:3, :3], from_xyz_rpy(0, 0, 0, 0, 0, np.radians(22.5))[:3, :3])
    assert np.allclose(interpolate_transform(T_a, T_b, 1.0), T_b)


def test_scan_between_odometry_poses_is_interpolated():
    buffer = OdometryBuffer(OdometryConfig(max_stamp_gap=0.5))
    buffer.add_odometry(10.0, from_xyz_rpy(0, 0, 0, 0, 0, 0))
    buffer.add_odometry(10.2, from_xyz_rpy(1, 0, 0, 0, 0, np.radians(10)))
    released = buffer.add_scan(10.05, "scan-a")
    assert [m.payload for m in released.matched] == ["scan-a"] and released.dropped == []
    assert np.allclose(released.matched[0].T_odom_base[:3, 3], [0.25, 0, 0])
    assert rotation_angle_deg(released.matched[0].T_odom_base[:3, :3]) == pytest.approx(2.5)


def test_scan_ahead_of_odometry_waits_then_is_released_or_dropped():
    buffer = OdometryBuffer(OdometryConfig(hold_time=0.3, max_stamp_gap=0.5))
    buffer.add_odometry(0.0, np.eye(4))
    assert buffer.add_scan(0.1, "early").matched == [] and buffer.pending == 1
    released = buffer.add_odometry(0.2, from_xyz_rpy(2, 0, 0, 0, 0, 0))
    assert [m.payload for m in released.matched] == ["early"]
    assert np.allclose(released.matched[0].T_odom_base[:3, 3], [1.0, 0, 0])
    # Odometry stops: the held scan is dropped once newer scans show it waited past hold_time.
    assert buffer.add_scan(0.3, "stale").matched == []
    assert buffer.add_scan(0.5, "next").dropped == []  # 0.5 - 0.3 < hold_time: still waiting
    released = buffer.add_scan(0.7, "later")
    assert released.dropped == [(0.3, "no_odometry")] and buffer.pending == 2
    assert buffer.dropped == {"no_odometry": 1}


def test_scans_outside_or_across_gaps_are_dropped_with_reasons():
    buffer = OdometryBuffer(OdometryConfig(max_stamp_gap=0.5, history=5.0))
    for stamp in (10.0, 10.1, 11.0):  # a 0.9 s gap
        buffer.add_odometry(stamp, from_xyz_rpy(stamp, 0, 0, 0, 0, 0))
    assert buffer.add_scan(10.5, "in the gap").dropped == [(10.5, "odometry_gap")]
    buffer.add_odometry(20.0, from_xyz_rpy(20.0, 0, 0, 0, 0, 0))  # 5 s of history: 10.x is forgotten
    assert buffer.add_scan(10.05, "forgotten").dropped == [(10.05, "before_odometry_history")]
    buffer.add_odometry(19.9, from_xyz_rpy(19.9, 0, 0, 0, 0, 0))  # out of order is fine
    released = buffer.add_scan(19.95, "ok")
    assert released.matched[0].T_odom_base[0, 3] == pytest.approx(19.95)
    assert buffer.dropped == {"odometry_gap": 1, "before_odometry_history": 1}


def test_exact_stamp_needs_no_neighbour():
    buffer = OdometryBuffer(OdometryConfig())
    buffer.add_odometry(5.0, from_xyz_rpy(1, 2, 3, 0, 0, 0))
    assert np.allclose(buffer.add_scan(5.0, "x").matched[0].T_odom_base[:3, 3], [1, 2, 3])


def test_kiss_icp_tracks_a_curved_drive():
    world = street_scene(seed=3)
    odometry = KissIcpOdometry(OdometryConfig(kiss_icp_voxel_size=0.5, kiss_icp_max_range=30.0))
    T_world_first = None
    for i in range(25):
        T_world_sensor = from_xyz_rpy(-10 + 0.8 * i, 0.02 * i * i, 1.7, 0.0, 0.0, 0.04 * i)
        T_world_first = T_world_sensor if T_world_first is None else T_world_first
        T_odom_base = odometry.register(scan(world, T_world_sensor, 30.0, seed=i), 0.1 * i)
    truth = invert(T_world_first) @ T_world_sensor
    distance = np.linalg.norm(truth[:3, 3])
    assert distance > 15.0
    assert np.linalg.norm(T_odom_base[:3, 3] - truth[:3, 3]) < 0.01 * distance
    assert rotation_angle_deg((invert(T_odom_base) @ truth)[:3, :3]) < 0.5


def test_kiss_icp_keeps_track_of_sparse_scans_through_a_sharp_turn():
    # Every 3rd scan of a drive: 3 m steps from a standing start, then a 75 degree corner between two
    # scans. KISS-ICP's constant-velocity guess misses both; untreated it ends tens of metres off.
    world = street_scene(seed=3)
    odometry = KissIcpOdometry(OdometryConfig(kiss_icp_voxel_size=0.5, kiss_icp_max_range=30.0))
    poses = [from_xyz_rpy(-20.0 + 3.0 * i, -5.0, 1.7, 0.0, 0.0, 0.0) for i in range(6)]
    for _ in range(5):
        poses.append(poses[-1] @ from_xyz_rpy(3.0, 0.0, 0.0, 0.0, 0.0, np.radians(75.0 if len(poses) == 6 else 0.0)))
    for i, T_world_sensor in enumerate(poses):
        T_odom_base = odometry.register(scan(world, T_world_sensor, 30.0, seed=i), 0.1 * i)
    truth = invert(poses[0]) @ poses[-1]
    assert np.linalg.norm(T_odom_base[:3, 3] - truth[:3, 3]) < 0.02 * 30.0
    assert rotation_angle_deg((invert(T_odom_base) @ truth)[:3, :3]) < 1.0
    assert odometry.turn_recoveries >= 1


def test_kiss_icp_predicts_a_scan_after_a_gap_where_the_vehicle_has_got_to():
    # 1.2 m a scan at 10 Hz, then six scans missing (shed by a node that fell behind): the next scan is 8.4 m on,
    # where a one-step prediction (1.2 m) leaves ICP 7 m off; the prediction scaled to the elapsed time lands.
    world = street_scene(seed=3)
    odometry = KissIcpOdometry(OdometryConfig(kiss_icp_voxel_size=0.5, kiss_icp_max_range=30.0))
    stamps = [0.1 * i for i in range(8)] + [0.1 * i for i in range(14, 20)]
    poses = [from_xyz_rpy(-20.0 + 12.0 * t, -5.0, 1.7, 0.0, 0.0, 0.0) for t in stamps]
    for i, (stamp, T_world_sensor) in enumerate(zip(stamps, poses)):
        T_odom_base = odometry.register(scan(world, T_world_sensor, 30.0, seed=i), stamp)
        truth = invert(poses[0]) @ T_world_sensor
        assert np.linalg.norm(T_odom_base[:3, 3] - truth[:3, 3]) < 0.2, f"scan {i} at {stamp:.1f} s"
