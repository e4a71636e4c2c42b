"""The one conversion between times in seconds and message stamps (integer nanoseconds).

Stamps are integer nanoseconds since the epoch: a float64 of ~1.7e9 s resolves only ~0.2 us, so
seconds are split into whole seconds and a rounded fraction before they meet nanoseconds.
A builtin_interfaces/Time holds int32 seconds: [0, 2^31) s.
"""

from __future__ import annotations

import math

NANOSECONDS = 1_000_000_000
MAX_STAMP_NS = 2**31 * NANOSECONDS - 1  # the last instant a builtin_interfaces/Time holds


def to_nanoseconds(seconds: float) -> int:
    """Integer nanoseconds of a time in [0, 2^31) s, rounded to the nanosecond; ValueError outside."""
    if not math.isfinite(seconds) or seconds < 0 or seconds >= 2**31:
        raise ValueError(f"time must be in [0, 2^31) s, got {seconds}")
    whole = math.floor(seconds)
    return min(whole * NANOSECONDS + round((seconds - whole) * NANOSECONDS), MAX_STAMP_NS)


def output_nanoseconds(seconds: float) -> int:
    """to_nanoseconds clamped into the range a stamp holds (NaN: 0), for outputs: no time an input
    carried may make publishing fail (the node also refuses such inputs on arrival)."""
    if not seconds >= 0.0:  # negative or NaN
        return 0
    return MAX_STAMP_NS if seconds >= 2**31 else to_nanoseconds(seconds)


def sec_nanosec(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) fields of a builtin_interfaces/Time at integer nanoseconds."""
    return divmod(int(stamp_ns), NANOSECONDS)


def stamp_problem(time_msg) -> str:
    """Why a builtin_interfaces/Time is not a time ("" when it is): nanosec is the fraction of a second, below
    1e9 (the ROS client libraries normalise it so); a bigger one is a corrupt header, not sec + nanosec // 1e9."""
    if not 0 <= time_msg.nanosec < NANOSECONDS:
        return f"nanosec {time_msg.nanosec} is not in [0, {NANOSECONDS})"
    return ""


# Input stamps a node takes (s): scan + transform_tolerance (<= 10 s) must still fit a ROS Time (int32 s).
STAMP_RANGE = (0.0, 2.0**31 - 11.0)


def input_stamp(time_msg) -> tuple[float, str]:
    """(seconds, "") of an input's builtin_interfaces/Time, or (seconds, why it is refused): no time, or one the
    outputs stamped from it could not carry (STAMP_RANGE)."""
    stamp, problem = time_to_seconds(time_msg), stamp_problem(time_msg)
    if not problem and not STAMP_RANGE[0] <= stamp < STAMP_RANGE[1]:
        problem = f"stamps must lie in [0, {STAMP_RANGE[1]:.0f}) s"
    return stamp, problem


def time_to_seconds(time_msg) -> float:
    """Seconds since the epoch of a builtin_interfaces/Time (any message object with sec, nanosec)."""
    return time_msg.sec + time_msg.nanosec * 1e-9


def stamp_nanoseconds(time_msg) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time, exactly."""
    return time_msg.sec * NANOSECONDS + time_msg.nanosec
