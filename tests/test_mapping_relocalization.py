"""ContinuedOdometry: a restarted session's odometry carried into the saved odometry frame from the
relocalized scan; scans before it are dropped, and a relocalized scan that gets no odometry is reported lost."""

import numpy as np

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.mapping.config import OdometryConfig
from predator_ros.mapping.odometry import ContinuedOdometry, OdometrySource

SAVED = from_xyz_rpy(40.0, -3.0, 0.5, 0.0, 0.0, np.radians(170))  # where relocalization put the scan at 10 s


def pose(x: float) -> np.ndarray:
    return from_xyz_rpy(x, 0.0, 0.0, 0.0, 0.0, np.radians(5 * x))  # the new session's own odometry


def test_later_scans_are_carried_by_the_offset_of_the_relocalized_one():
    odometry = ContinuedOdometry(OdometrySource(OdometryConfig()), 10.0, SAVED)
    for stamp in (9.0, 10.0, 11.0):
        assert odometry.odometry(stamp, pose(stamp - 9.0)).matched == []
    early = odometry.scan(9.0, None)  # matched before the relocalized scan: not in the saved frame yet
    assert early.matched == [] and early.dropped == [(9.0, "before_relocalization")]
    first, second = odometry.scan(10.0, None).matched + odometry.scan(11.0, None).matched
    assert np.allclose(first.T_odom_base, SAVED)
    # The motion between the two scans is the new odometry's, now in the saved frame.
    assert np.allclose(np.linalg.inv(first.T_odom_base) @ second.T_odom_base, np.linalg.inv(pose(1.0)) @ pose(2.0))
    assert not odometry.lost and odometry.newest_scan == 11.0


def test_a_relocalized_scan_without_odometry_is_lost():
    odometry = ContinuedOdometry(OdometrySource(OdometryConfig(hold_time=0.5)), 10.0, SAVED)
    assert odometry.scan(10.0, None).matched == []  # waits for odometry
    released = odometry.odometry(12.0, pose(3.0))  # past hold_time: dropped, nothing to carry from
    assert [stamp for stamp, _ in released.dropped] == [10.0]
    assert odometry.lost and odometry.T_saved_odom_odom is None
