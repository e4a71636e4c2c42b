"""Counters and per-stage timings of the pipeline, for progress bars, logs and summary.json."""

from __future__ import annotations

import threading
import time
from collections import Counter, defaultdict, deque
from contextlib import contextmanager

import numpy as np

# Recent samples kept per stage: enough for a stable p95, bounded for week-long runs.
TIMING_WINDOW = 2000


class MappingStats:
    """Thread-safe counts (scans, keyframes, candidates, verified, accepted, rejected/dropped by reason,
    evictions, odometry breaks by reason) and timings per stage (count, total, and median/p95/max over the recent window)."""

    def __init__(self):
        self._lock = threading.Lock()
        self.counts: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()  # by the name of each failed check
        self.dropped: Counter[str] = Counter()  # scans and candidates, by reason
        self.evictions: Counter[str] = Counter()  # by what: encoding, cloud, keyframe
        self.odometry_breaks: Counter[str] = Counter()  # where the odometry lost its track, by reason
        self._timing_total: dict[str, float] = defaultdict(float)
        self._timing_count: Counter[str] = Counter()
        self._timing_recent: dict[str, deque] = defaultdict(lambda: deque(maxlen=TIMING_WINDOW))

    def add(self, counter: str, key: str, amount: int = 1) -> None:
        """E.g. add("counts", "scans") or add("dropped", "queue_full")."""
        with self._lock:
            getattr(self, counter)[key] += amount

    def add_all(self, counter: str, keys) -> None:
        with self._lock:
            getattr(self, counter).update(keys)

    @contextmanager
    def time(self, stage: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.record_time(stage, time.perf_counter() - start)

    def record_time(self, stage: str, seconds: float) -> None:
        with self._lock:
            self._timing_total[stage] += seconds
            self._timing_count[stage] += 1
            self._timing_recent[stage].append(seconds)

    def timings(self) -> dict[str, dict[str, float]]:
        with self._lock:
            summary = {}
            for stage, samples in self._timing_recent.items():
                recent = np.asarray(samples)
                summary[stage] = {
                    "count": self._timing_count[stage],
                    "total_s": self._timing_total[stage],
                    "median_s": float(np.median(recent)),
                    "p95_s": float(np.percentile(recent, 95)),
                    "max_s": float(recent.max()),
                }
            return summary

    def as_dict(self) -> dict:
        """Plain JSON-ready snapshot."""
        timings = self.timings()
        with self._lock:
            return {
                "counts": dict(self.counts),
                "rejected": dict(self.rejected),
                "dropped": dict(self.dropped),
                "evictions": dict(self.evictions),
                "odometry_breaks": dict(self.odometry_breaks),
                "timings": timings,
            }

    def progress(self) -> dict[str, int]:
        """The few numbers a progress bar shows."""
        with self._lock:
            return {key: self.counts[key] for key in ("keyframes", "candidates", "verified", "accepted")}
