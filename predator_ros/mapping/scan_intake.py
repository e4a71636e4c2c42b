"""How clouds get from DDS to the registrar's scan thread, and what is counted on the way.

The subscription callback only puts each message into a ScanBacklog, so DDS is always read at once and
nothing piles up unseen in the middleware's history; the scan thread takes them in order. When odometry
cannot keep up, the backlog sheds its oldest message for each new one (counted), also when the waiting messages
exceed a size in bytes: the newest scans, where the robot is now, are the ones processed. What never reached the node is counted twice over: by the
middleware's message-lost event where it reports one, and by StreamGaps from the stamps of what arrived.
"""

from __future__ import annotations

import threading
from collections import deque
from typing import Any

import numpy as np


class ScanBacklog:
    """At most `size` items, and `max_bytes` of them, waiting for one consumer; a put beyond either sheds the
    oldest (the newest always stays, whatever its size)."""

    def __init__(self, size: int, max_bytes: int):
        self.size, self.max_bytes = size, max_bytes
        self.shed = 0
        self.bytes = 0  # of the waiting items
        self._items: deque[tuple[Any, int]] = deque()
        self._ready = threading.Condition()

    def __len__(self) -> int:
        return len(self._items)

    def put(self, item: Any, nbytes: int = 0) -> None:
        with self._ready:
            self._items.append((item, nbytes))
            self.bytes += nbytes
            while len(self._items) > 1 and (len(self._items) > self.size or self.bytes > self.max_bytes):
                self.bytes -= self._items.popleft()[1]
                self.shed += 1
            self._ready.notify()

    def get(self, timeout: float) -> Any | None:
        """The oldest waiting item, or None after `timeout` s without one."""
        with self._ready:
            if not self._items:
                self._ready.wait(timeout)
            if not self._items:
                return None
            item, nbytes = self._items.popleft()
            self.bytes -= nbytes
            return item


class StreamGaps:
    """Messages missing from a periodic stream, estimated from the stamps that arrived: a gap of k typical
    periods (the median of the recent ones) means k - 1 messages never came. A jump of more than MAX_GAP
    periods, either way, is a wild stamp or a restarted stream, not losses: counting starts over there."""

    WINDOW = 50  # recent periods the typical one is the median of
    MIN_PERIODS = 5  # periods seen before gaps are counted
    MAX_GAP = 100  # periods

    def __init__(self):
        self.missing = 0
        self._periods: deque[float] = deque(maxlen=self.WINDOW)
        self._last: float | None = None

    def add(self, stamp: float) -> None:
        period = stamp - self._last if self._last is not None else None
        typical = float(np.median(self._periods)) if len(self._periods) >= self.MIN_PERIODS else None
        if period is None or (typical is not None and abs(period) > self.MAX_GAP * typical):
            self._last = stamp
        elif period > 0:
            if typical is not None:
                self.missing += max(int(round(period / typical)) - 1, 0)
            self._periods.append(period)
            self._last = stamp
