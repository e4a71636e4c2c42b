"""Bounded, thread-safe queue of loop candidates between the scan thread and the verifier thread.

Verification (PREDATOR on CPU) can be slower than keyframes arrive. The queue never blocks the
producer: when full it drops by a stated policy and returns what it dropped so it is counted.
'drop_oldest' keeps the newest candidates, where the robot is now; but one revisit proposes a few candidates
a keyframe for many keyframes, so on a slow machine it flushes the candidates of the revisit before it, which
then closes no loop. 'drop_crowded' (the default) drops the oldest candidate of a revisit that has a newer one
waiting, so every revisit keeps its newest candidates until the verifier gets to them.
"""

from __future__ import annotations

import threading
from collections import deque

from predator_ros.mapping.candidates import Candidate
from predator_ros.mapping.config import QueueConfig

# Candidates whose sources and targets both lie within this many keyframe ids are of one revisit (a pass along a
# place driven before; keyframes are 1-3 m apart).
SAME_REVISIT_IDS = 10


def same_revisit(a: Candidate, b: Candidate) -> bool:
    return abs(a.source_id - b.source_id) <= SAME_REVISIT_IDS and abs(a.target_id - b.target_id) <= SAME_REVISIT_IDS


class VerificationQueue:
    def __init__(self, config: QueueConfig):
        self.config = config
        self._items: deque[Candidate] = deque()
        self._ready = threading.Condition()
        self._woken = False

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
                index = self._crowded(candidate) if self.config.drop_policy == "drop_crowded" else 0
                dropped.append(self._items[index])
                del self._items[index]
            self._items.append(candidate)
            self._ready.notify()
            return dropped

    def _crowded(self, newest: Candidate) -> int:
        """Index of the oldest waiting candidate with a newer one (`newest` included) of its revisit; 0 when every
        waiting candidate is its revisit's only one. Requests from outside (services) are never chosen so."""
        items = [*self._items, newest]
        for index, candidate in enumerate(items[:-1]):
            if not candidate.external and any(same_revisit(candidate, later) for later in items[index + 1 :]):
                return index
        return 0

    def put_all(self, candidates: list[Candidate]) -> list[Candidate]:
        """Enqueue each in turn; return all the candidates dropped to make room."""
        return [dropped for candidate in candidates for dropped in self.put(candidate)]

    def get(self, timeout: float | None = 0.0) -> Candidate | None:
        """The oldest candidate, waiting up to `timeout` s (None: forever) or until `wake`; None when there is none."""
        with self._ready:
            self._ready.wait_for(lambda: self._items or self._woken, timeout=timeout)
            self._woken = False
            return self._items.popleft() if self._items else None

    def wake(self) -> None:
        """End a `get` that is waiting (or the next one) with no candidate: the worker has other work."""
        with self._ready:
            self._woken = True
            self._ready.notify_all()

    def clear(self) -> list[Candidate]:
        with self._ready:
            items, self._items = list(self._items), deque()
            return items
