"""How clouds get from DDS to the registrar's scan thread, and what is counted on the way.

The subscription callback only puts each message into a ScanBacklog, so DDS is always read at once and
nothing piles up unseen in the middleware's history; the scan thread takes them in order. When odometry
cannot keep up, the backlog sheds its oldest message for each new one (counted), also when the waiting messages
exceed a size in bytes: the newest scans, where the robot is now, are the ones processed. Each cloud shed is one the
odometry never sees: a stretch of them is a gap after which the pipeline reports an odometry break (odometry.py,
OdometryWatch) and starts a new odometry segment, never silently. The node's mapping thread has a ScanBacklog of
its own (LoopClosurePipeline.map_on_own_thread): what that one sheds had its odometry, and only misses its keyframe.
What never reached the node is counted twice over: by the middleware's message-lost event where it reports one,
and by StreamGaps from the stamps of what arrived.
InputBook keeps the node's counts of its inputs and the warnings it gave once (ROS-free, as the rest here).
"""

from __future__ import annotations

import threading
from collections import Counter, OrderedDict, deque
from typing import Any

import numpy as np

MB = 2**20


class ScanBacklog:
    """At most `size` items, and `max_bytes` of them, waiting for one consumer; a put beyond either sheds one that
    may be shed (an item put with `shed=False` never is; the newest always stays, whatever its size).

    The backlog is thinned evenly: the item shed is the one whose loss leaves the shortest run of items missing
    (ties: the oldest). Under a steady overload the consumer then gets every second or third scan, gaps KISS-ICP
    bridges with its time-scaled prediction, and a stall up to the backlog's span in periods leaves gaps of a few
    periods; shedding the oldest left one gap as long as the stall, which breaks the odometry's track."""

    def __init__(self, size: int, max_bytes: int):
        self.size, self.max_bytes = size, max_bytes
        self.shed = 0
        self.bytes = 0  # of the waiting items
        self._items: deque[list] = deque()  # [item, nbytes, may be shed, items shed just before it]
        self._ready = threading.Condition()

    def __len__(self) -> int:
        return len(self._items)

    def put(self, item: Any, nbytes: int = 0, shed: bool = True) -> None:
        with self._ready:
            self._items.append([item, nbytes, shed, 0])
            self.bytes += nbytes
            while len(self._items) > self.size or self.bytes > self.max_bytes:
                items = self._items
                gaps = [(items[k][3] + items[k + 1][3], k) for k in range(len(items) - 1) if items[k][2]]
                if not gaps:
                    break
                _, k = min(gaps)
                items[k + 1][3] += items[k][3] + 1
                self.bytes -= items[k][1]
                del items[k]
                self.shed += 1
            self._ready.notify()

    def get(self, timeout: float) -> Any | None:
        """The oldest waiting item, or None after `timeout` s without one."""
        with self._ready:
            if not self._items:
                self._ready.wait(timeout)
            if not self._items:
                return None
            item, nbytes, _, _ = self._items.popleft()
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


# Why a dropped scan was dropped, for the log line that reports the first of each reason.
DROP_HINTS = {
    "no_odometry": " (see odometry.hold_time)",
    "odometry_gap": " (see odometry.max_stamp_gap)",
    "stamp_not_increasing": ": its stamp is not after the previous scan's",
    "stamp_jump": " (its stamp is more than scan.max_stamp_jump after the previous scan's)",
    "odometry_no_fit": ": it fits the previous scans nowhere (not a LiDAR scan of this place?)",
    "too_few_points": " (see scan.min_points)",
    "degenerate_extent": " (see scan.min_extent)",
}
# Why the odometry lost its track (OdometryWatch), for its log line.
BREAK_HINTS = {
    "scan_gap": ": scans missing before it, see odometry.break_gap_periods",
    "implausible_speed": ": a failed registration, see odometry.break_max_speed",
    "implausible_turn": ": a failed registration, see odometry.break_max_turn_rate_deg",
}
STAMP_DROPS = ("stamp_not_increasing", "stamp_jump")  # rare and telling: each is logged (throttled), with the count
CLOUD_PROBLEMS = ("malformed", "no_finite_points", "bad_stamp")  # clouds the node could not read


class InputBook:
    """What a node counts of its inputs, and what it has warned of: clouds taken from DDS, received (with their
    finite points), shed by the backlog, reported lost by the middleware and missing by stamp; odometry
    messages; inputs not used, by reason; when each candidate was queued (its latency to the verdict)."""

    def __init__(self, backlog: ScanBacklog, mapping: ScanBacklog):
        """`backlog`: the clouds waiting for the scan thread; `mapping`: the scans waiting for the mapping thread
        (LoopClosurePipeline.map_on_own_thread)."""
        self.backlog, self.mapping, self.stream_gaps = backlog, mapping, StreamGaps()
        self.clouds_taken = self.clouds_received = self.points_received = self.odometry_received = 0
        self.messages_lost = 0  # what the middleware reported lost
        self.rejected: Counter[str] = Counter()  # inputs not used, by reason
        self.warned: set[str] = set()  # the keys of the warnings given once
        self._queued_at: OrderedDict[tuple[int, int], float] = OrderedDict()  # candidate -> enqueue time
        self._queued_lock = threading.Lock()  # the scan thread adds, the worker and services take

    def behind(self, limit: int) -> bool:
        """More than `limit` clouds wait for the scan thread, or scans for the mapping thread."""
        return len(self.backlog) > limit or len(self.mapping) > limit

    def reject(self, reason: str) -> int:
        """Count an input not used; returns how many of `reason` so far."""
        self.rejected[reason] += 1
        return self.rejected[reason]

    def first(self, key: str) -> bool:
        """True the first time `key` is asked for: the warning it stands for is due."""
        if key in self.warned:
            return False
        self.warned.add(key)
        return True

    def lost(self, total_count: int) -> bool:
        """The middleware's message-lost count; False for a count that cannot be true (ignored)."""
        if total_count >= 2**31:  # Fast DDS (Kilted wheels) was seen reporting 2^64 - 2^31 and the like
            return False
        self.messages_lost = max(self.messages_lost, int(total_count))
        return True

    def queued(self, candidates, dropped, now: float, queue_size: int) -> None:
        """Note when `candidates` were queued and forget the `dropped` ones (of a queue of `queue_size`)."""
        with self._queued_lock:
            for candidate in candidates:
                self._queued_at[(candidate.source_id, candidate.target_id)] = now
            for candidate in dropped:
                self._queued_at.pop((candidate.source_id, candidate.target_id), None)
            while len(self._queued_at) > 4 * queue_size:  # skipped ones never come back
                self._queued_at.popitem(last=False)

    def latency(self, source_id: int, target_id: int, now: float) -> float | None:
        """Seconds since the pair was queued (None when it was not, e.g. a service request)."""
        with self._queued_lock:
            queued = self._queued_at.pop((source_id, target_id), None)
        return None if queued is None else now - queued

    def notes(self, events, dropped: dict, config, breaks: dict) -> list[tuple[str, str, str]]:
        """What to log of a pipeline step's ScanEvents: (how, key, message), how 'throttled' (each, throttled),
        'once' (the first of `key`) or 'warning'. `dropped`: the pipeline's drop counts; `config`: its
        MappingConfig; `breaks`: its odometry breaks by reason."""
        notes = []
        for stamp, reason in events.dropped:
            message = f"dropped the scan at {stamp:.3f} s: {reason}{DROP_HINTS.get(reason, '')}"
            if reason in STAMP_DROPS:
                notes.append(("throttled", reason, f"{message} [{dropped[reason]} so far]"))
            else:
                notes.append(("once", f"drop:{reason}", f"{message}; more are counted in ~/stats"))
        if events.timeline_restart is not None:
            previous, first, session = events.timeline_restart
            notes.append(
                (
                    "warning",
                    "timeline",
                    f"the scan stamps moved from {previous:.3f} s to {first:.3f} s and stayed there "
                    f"({config.scan.timeline_restart} scans in a row): took that as the new timeline; mapping goes "
                    f"on in session {session}, a new odometry segment (timeline_restarts in ~/stats)",
                )
            )
        for stamp, reason, session in events.odometry_breaks:
            shed = f"; the backlog shed {self.backlog.shed} clouds so far" if self.backlog.shed else ""
            notes.append(
                (
                    "throttled",
                    "odometry_break",
                    f"the odometry lost its track at the scan at {stamp:.3f} s ({reason}{BREAK_HINTS[reason]}{shed}): "
                    f"KISS-ICP starts afresh there, in session {session}, a new odometry segment with no edge to the "
                    f"keyframes before [{breaks[reason]} {reason} so far; odometry_breaks in ~/stats]",
                )
            )
        if events.queue_dropped:
            notes.append(
                (
                    "throttled",
                    "queue",
                    f"verification is behind: the queue (queue.size={config.queue.size}) dropped "
                    f"{len(events.queue_dropped)} candidates ({config.queue.drop_policy})",
                )
            )
        for eviction in events.evictions:
            notes.append(
                (
                    "once",
                    f"evict:{eviction.what}",
                    f"memory bound reached: from now on the {eviction.what} of the oldest keyframes is dropped "
                    f"(first: keyframe {eviction.keyframe_id}; see keyframe.max_*)",
                )
            )
        return notes

    @property
    def clouds_rejected(self) -> int:
        return sum(self.rejected[reason] for reason in CLOUD_PROBLEMS)

    def counts(self) -> dict:
        """The input half of ~/stats."""
        return {
            "clouds_taken": self.clouds_taken,
            "clouds_shed": self.backlog.shed,
            "clouds_lost_reported": self.messages_lost,
            "clouds_missing_by_stamp": self.stream_gaps.missing,
            "clouds_received": self.clouds_received,
            "points_received": self.points_received,
            "odometry_received": self.odometry_received,
            "rejected_inputs": dict(self.rejected),
            "backlog_length": len(self.backlog),
            "backlog_mb": round(self.backlog.bytes / MB, 1),
            "scans_unmapped": self.mapping.shed,  # had odometry, but mapping was too far behind for their keyframes
            "mapping_backlog_length": len(self.mapping),
        }

    def summary(self, progress: dict, dropped: dict, breaks: dict) -> str:
        text = (
            f"received {self.clouds_received} clouds ({self.points_received} finite points), skipped "
            f"{self.clouds_rejected} unusable, shed {self.backlog.shed}"
            + (f", {self.mapping.shed} not mapped" if self.mapping.shed else "")
            + f"; {progress['keyframes']} keyframes, "
            f"{progress['candidates']} "
            f"candidates, {progress['verified']} verified, {progress['accepted']} accepted"
        )
        text += f"; dropped {dict(dropped)}" if dropped else ""
        return text + (f"; odometry breaks {dict(breaks)}" if breaks else "")
