"""Bounded, thread-safe queue of loop candidates between the scan thread and the verifier thread.

Verification (PREDATOR on CPU) can be slower than keyframes arrive. The queue never blocks the
producer: when full it drops by a stated policy and returns what it dropped so it is counted.
'drop_oldest' is the default because the newest candidates are where the robot is now.
"""

from __future__ import annotations

import threading
from collections import deque

from predator_ros.mapping.candidates import Candidate
from predator_ros.mapping.config import QueueConfig


class VerificationQueue:
    def __init__(self, config: QueueConfig):
        self.config = config
        self._items: deque[Candidate] = deque()
        self._ready = threading.Condition()

    def __len__(self) -> int:
        with self._ready:
            return len(self._items)

    def put(self, candidate: Candidate) -> list[Candidate]:
        """Enqueue; return the candidates dropped to make room (or this one, under 'drop_newest')."""
        with self._ready:
            dropped = []
            if len(self._items) >= self.config.size:
                if self.config.drop_policy == "drop_newest":
                    return [candidate]
                dropped.append(self._items.popleft())
            self._items.append(candidate)
            self._ready.notify()
            return dropped

    def get(self, timeout: float | None = 0.0) -> Candidate | None:
        """The oldest candidate, waiting up to `timeout` s (None: forever); None when there is none."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._items, timeout=timeout):
                return None
            return self._items.popleft()

    def clear(self) -> list[Candidate]:
        with self._ready:
            items, self._items = list(self._items), deque()
            return items
