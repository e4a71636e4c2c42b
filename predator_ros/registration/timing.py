"""Per-stage wall-clock timing for RegistrationResult.timings."""

from __future__ import annotations

import time
from contextlib import contextmanager


@contextmanager
def timed(timings: dict[str, float], stage: str):
    """Add the time spent in the `with` body to timings[stage] (stages may repeat)."""
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[stage] = timings.get(stage, 0.0) + time.perf_counter() - start
