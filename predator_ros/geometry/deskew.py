"""Motion compensation of a spinning LiDAR sweep: each point is measured from the sensor pose at its own
firing time, but reported in one frame; moving with it at 20 m/s smears a 0.1 s sweep by 2 m.

`deskew` moves every point into the sensor frame at the scan stamp, the sensor moving at constant velocity
(in its own frame) through two known poses: at time t after the first one it has turned exp(t * omega) and
moved t * v, the interpolation of `interpolate_transform`, extrapolated for times outside the two.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from predator_ros.geometry.transforms import invert, transform_points


def deskew(
    points: np.ndarray,
    times: np.ndarray,
    T_stamp_start: np.ndarray,
    T_stamp_end: np.ndarray,
    start_s: float,
    end_s: float,
) -> np.ndarray:
    """Points (N, 3), each in the sensor frame at its firing time (s from the stamp; negative before it),
    moved into the sensor frame at the stamp, given the sensor poses (in that frame) at start_s and end_s."""
    step = invert(T_stamp_start) @ T_stamp_end
    span = end_s - start_s
    rates, velocity = Rotation.from_matrix(step[:3, :3]).as_rotvec() / span, step[:3, 3] / span
    elapsed = np.asarray(times, dtype=np.float64)[:, None] - start_s
    in_start_frame = Rotation.from_rotvec(elapsed * rates).apply(points) + elapsed * velocity
    return transform_points(T_stamp_start, in_start_frame)


DESKEWED, NOT_DESKEWED, TURNING, NO_MOTION_YET = "deskewed", "not_deskewed", "turning", "no_motion_yet"


def deskew_by_last_step(
    points: np.ndarray,
    times: np.ndarray,
    poses: list[np.ndarray],
    stamps: list[float],
    max_step_s: float,
    max_turn_error_deg: float,
) -> tuple[np.ndarray | None, str]:
    """`deskew` under constant velocity: the sweep moves as the last step did. `poses` and `stamps` are the
    last three scans' (T_odom_base, s), this scan's last. Returns (points, DESKEWED); (points as they are,
    NOT_DESKEWED) when a step is not in (0, max_step_s] s, as no motion is known; (None, TURNING) when the turn
    rate changed from the step before so much that the same change again would leave the sweep's end turned by
    over max_turn_error_deg: the sweep is smeared by a turn that neither the scan as it is nor constant velocity
    describes."""
    steps = [invert(a) @ b for a, b in zip(poses[:-1], poses[1:])]
    durations = np.diff(stamps)
    if not (durations.min() > 0.0 and durations.max() <= max_step_s):
        return points, NOT_DESKEWED
    rates = [Rotation.from_matrix(T[:3, :3]).as_rotvec() / dt for T, dt in zip(steps, durations)]
    if np.degrees(np.linalg.norm(rates[1] - rates[0])) * np.ptp(times) > max_turn_error_deg:
        return None, TURNING
    return deskew(points, times, np.eye(4), steps[1], 0.0, durations[1]), DESKEWED
