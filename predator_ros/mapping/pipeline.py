"""The loop-closure pipeline shared by the ROS node and the offline replay: a recipe of steps done elsewhere.

Two entry points, meant for two threads:
  process_scan()   scan thread:   checks -> odometry -> keyframe? -> deskew -> pose-graph node -> candidates -> queue
  verify_pending() worker thread: new keyframes' edges by ICP -> queue -> encode once -> verify -> accept?
                                  -> loop edge -> event
The node splits the scan thread in two (map_on_own_thread): process_scan gives each scan its odometry, and
map_next() does the rest on a mapping thread, so the odometry keeps the sensor's rate.
The steps live in scan_checks.py, odometry.py, odometry_edges.py, candidates.py, acceptance.py; the map they
build (keyframes, pose graph, loops, sessions) in keyframe_map.py, under one lock held only for bookkeeping.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping import storage
from predator_ros.mapping.acceptance import verification_failed, verify_and_decide
from predator_ros.mapping.candidates import Candidate
from predator_ros.mapping.config import ConfigError, MappingConfig
from predator_ros.mapping.events import LoopEvent, PairOutcome, ScanEvents
from predator_ros.mapping.keyframe_map import Encoder, KeyframeMap, Verifier
from predator_ros.mapping.odometry import ContinuedOdometry, MatchedScan, OdometrySource, OdometryWatch, Released
from predator_ros.mapping.scan_checks import RESTART, RecentMotion, StampTimeline, checked_scan
from predator_ros.mapping.scan_intake import ScanBacklog
from predator_ros.mapping.verification_queue import VerificationQueue
from predator_ros.registration.concurrency import run_both

# Keyframes whose edge ICP has not measured yet before the scan thread measures the oldest itself (bounded memory
# when nothing calls verify_pending; a node's worker keeps it near 0).
EDGE_BACKLOG = 20


class LoopClosurePipeline(KeyframeMap):
    def __init__(
        self,
        config: MappingConfig,
        verifier: Verifier,
        encoder: Encoder | None = None,
        prior_verifier: Verifier | None = None,
    ):
        """`verifier` registers candidate pairs; `prior_verifier`, a local method, adds the from-prior
        hypothesis next to a global verifier's (acceptance.prior_hypothesis)."""
        super().__init__(config, encoder)
        self.verifier, self.prior_verifier = verifier, prior_verifier
        self.queue = VerificationQueue(config.queue)
        self.odometry = OdometrySource(config.odometry)
        self._new_timelines()
        self._motion = RecentMotion()  # deskews the keyframes
        self._worker_busy = False  # verify_pending is measuring edges or verifying, not waiting for work
        self._scan_lock = threading.Lock()  # scan-path calls in turn: odometry and keyframes are sequential
        self._mapping: ScanBacklog | None = None  # the mapping steps waiting for map_next; None: mapped at once
        self._mapping_lock = threading.Lock()  # mapping steps in turn

    # ---- scan thread -------------------------------------------------------------------------------------

    def process_scan(
        self,
        stamp: float,
        points: np.ndarray,
        T_odom_base: np.ndarray | None = None,
        point_times: np.ndarray | None = None,
    ) -> ScanEvents:
        """Feed one scan (N, 3) in the base frame; odometry given, from KISS-ICP, or matched by stamp.
        `point_times` (N,), each point's firing time in s from `stamp`, has keyframes deskewed (geometry/deskew.py).
        Scans that cannot be used (scan_checks.py; stamps not after the last scan's) are dropped, counted."""
        events = ScanEvents()
        self.stats.add("counts", "scans")
        # 1. Checks: shape, point times, stamp, the points themselves (scan_checks.py).
        points, problem = checked_scan(stamp, points, point_times, self.config.scan)
        if problem:
            return self._drop_scan(events, stamp, problem)
        # 2. Stamp order: a restarted timeline is a new session (odometry cannot continue into it).
        previous, timeline = self.scan_timeline.newest, self.scan_timeline.check(stamp)
        if timeline == RESTART:
            with self._scan_lock:
                self._restart_odometry()
            self._then_map(partial(self._timeline_session, previous, stamp), events, shed=False)
            self.scan_timeline.check(stamp)  # the first stamp of the new session's timeline
            self.stats.add("counts", "timeline_restarts")
        elif timeline:
            return self._drop_scan(events, stamp, timeline)
        # 3. Odometry, then each scan it released with a pose (_process_posed_scan).
        with self._scan_lock:
            with self.stats.time("odometry"):
                released = self.odometry.scan(stamp, points, T_odom_base)
                if T_odom_base is None and self.config.odometry.source == "kiss_icp":
                    released = self._watched(released, events)
            self._process_released(released, events)
        # 4. The edge backlog, outside the scan lock (odometry is not held up), only when it grew long.
        if self._mapping is None:
            self.measure_edges(max_pending=EDGE_BACKLOG)
        return events

    def add_odometry(self, stamp: float, T_odom_base: np.ndarray) -> ScanEvents:
        """Feed one odometry pose (odometry.source 'topic'); processes the held scans it can now match."""
        events = ScanEvents()
        if not np.isfinite(stamp):  # it would break the stamp order of the odometry history
            self.stats.add("dropped", "odometry_bad_stamp")
            return events
        timeline = self.odometry_timeline.check(stamp)
        if timeline == RESTART:  # the old timeline's history would be matched against this one's scans
            with self._scan_lock:
                self._process_released(self.odometry.forget_odometry(), events)
            self.stats.add("counts", "odometry_timeline_restarts")
        elif timeline:
            self.stats.add("dropped", f"odometry_{timeline}")
            return events
        with self._scan_lock:
            self._process_released(self.odometry.odometry(stamp, T_odom_base), events)
        if self._mapping is None:
            self.measure_edges(max_pending=EDGE_BACKLOG)
        return events

    def map_on_own_thread(self, backlog: ScanBacklog) -> None:
        """From now on each scan's mapping (keyframe, place, candidates; the session starts between them) waits in
        `backlog` for map_next() on another thread: the scan path only gives scans their odometry, whatever a
        keyframe costs on a busy machine. When mapping falls behind, `backlog` sheds scans' mapping, spread evenly
        (`scans_unmapped` in the node's ~/stats: keyframes and candidates lost, never the odometry's input)."""
        self._mapping = backlog

    @property
    def maps_on_own_thread(self) -> bool:
        return self._mapping is not None

    def map_next(self, timeout: float) -> ScanEvents | None:
        """Map the oldest waiting scan (or start its session), waiting up to `timeout` s for one; None when none came."""
        step = self._mapping.get(timeout)
        if step is None:
            return None
        events = ScanEvents()
        with self._mapping_lock:
            step(events)
        self.measure_edges(max_pending=EDGE_BACKLOG)
        return events

    def _then_map(self, step, events: ScanEvents, nbytes: int = 0, shed: bool = True) -> None:
        """Run a mapping step on `events` now, or queue it (holding `nbytes` of points) for map_next
        (map_on_own_thread); `shed`: the backlog may drop it (a scan's mapping may go, a session start may not)."""
        if self._mapping is None:
            step(events)
        else:
            self._mapping.put(step, nbytes, shed)

    def continue_odometry(self, stamp: float, T_saved_odom_base: np.ndarray) -> None:
        """Carry the odometry into the saved odometry frame from here: the scan at `stamp` lies at
        `T_saved_odom_base` (a start-up relocalization; ContinuedOdometry)."""
        with self._scan_lock:  # odometry must not be released half-carried
            self.odometry = ContinuedOdometry(self.odometry, stamp, T_saved_odom_base)
            self._watch.forget()  # the carried poses are in another frame

    def release_lost_odometry(self) -> bool:
        """True, and the odometry as it was before `continue_odometry`, when the relocalized scan got no
        odometry (so the caller relocalizes again); else False."""
        odometry = self.odometry
        if not (isinstance(odometry, ContinuedOdometry) and odometry.lost):
            return False
        with self._scan_lock:
            self.odometry = odometry.source
            self._watch.forget()
        return True

    def _watched(self, released: Released, events: ScanEvents) -> Released:
        """KISS-ICP's scan (the one it registered, if any), checked for a lost track (OdometryWatch). On a break the
        scan starts a new odometry segment, a session (sessions.py): KISS-ICP afresh from it, its first keyframe
        with no edge to the keyframes before. No edge rather than a weak one: the pose graph only knows "no edge"
        between sessions, and there the design already does what a broken edge needs: the segment hangs by a gauge
        prior until its first loop moves it onto the map, its candidates across the break come from place
        recognition and are verified prior-free, and acceptance never judges a loop by the odometry across it (a
        weak edge would still serve as that prior and as the ICP edge's starting guess)."""
        if not released.matched:
            return released
        scan = released.matched[0]
        reason, T_odom_base = self._watch.check(scan.stamp, scan.T_odom_base)
        if not reason:
            return released
        self.stats.add("odometry_breaks", reason)
        source = self.odometry.source if isinstance(self.odometry, ContinuedOdometry) else self.odometry
        # The new frame is carried to the best guess of the scan's pose, so the trajectory and /tf go on from there.
        self.odometry = ContinuedOdometry(source, scan.stamp, T_odom_base)
        restarted = self.odometry.restart_at(scan.stamp, scan.payload)
        self._watch.restart(scan.stamp, T_odom_base)
        self._then_map(partial(self._break_session, scan.stamp, reason), events, shed=False)
        return Released(restarted.matched, released.dropped + restarted.dropped)

    def _break_session(self, stamp: float, reason: str, events: ScanEvents) -> None:
        """The mapping side of an odometry break: a new session, drawn where the map had the odometry frame."""
        events.odometry_breaks.append((stamp, reason, self._new_session(self.T_map_odom())))

    def _timeline_session(self, previous: float, first: float, events: ScanEvents) -> None:
        """The mapping side of restarted scan stamps: a new session."""
        events.timeline_restart = (previous, first, self._new_session())

    def _process_released(self, released: Released, events: ScanEvents) -> None:
        for stamp, reason in released.dropped:
            self._drop_scan(events, stamp, reason)
        for scan in released.matched:
            self._then_map(partial(self._process_posed_scan, scan), events, scan.payload.nbytes)

    def _process_posed_scan(self, scan: MatchedScan, events: ScanEvents) -> None:
        events.scans_processed += 1
        self._motion.add(scan.stamp, scan.T_odom_base)  # its motion deskews the next keyframes
        # 1. Keyframe? Only when the base moved or turned enough since the last one; further while keyframes wait
        #    for a busy worker (keyframe.backlog_widening).
        session_start = self.keyframe_due(scan.T_odom_base, self._widening())
        if session_start is None:
            return
        # 2. Its cloud: deskewed (else the next scan that moved enough is the keyframe), voxelised, described.
        points = self._motion.deskewed(scan.payload, self.config, self.stats)
        if points is None:
            self.sessions.fresh = session_start
            return
        with self.stats.time("voxelise"):
            cloud = voxel_downsample(points, self.config.keyframe.voxel_size)
        place = self.describe(scan.T_odom_base, cloud)
        with self._lock:
            # 3. Stored, and a pose-graph node with the odometry motion as its edge, re-measured by ICP later, off
            #    this thread (measure_edges).
            keyframe = self.add_keyframe(scan.stamp, scan.T_odom_base, cloud, place, events)
            if self.edges is not None:
                self.edges.add(keyframe.id, cloud, scan.T_odom_base, session_start)
                self.queue.wake()  # an idle worker measures it now, so only a busy one leaves it waiting
            # 4. Candidates: earlier keyframes nearby or alike, far enough back, unless a loop was just closed here
            #    (then, in a session tied to the map, only earlier sessions' places that loop did not close).
            suppressed = self.search.suppressed(keyframe.id)
            if suppressed:
                events.suppressed += 1
                self.stats.add("counts", "suppressed")
                if not self.sessions.tied():
                    return
            candidates = self.candidates(keyframe.id, place, suppressed)
        # 5. Queue them for the verifier thread; the queue is bounded and says what it dropped.
        self.stats.add("counts", "candidates", len(candidates))
        events.candidates += candidates
        dropped = self.queue.put_all(candidates)
        if dropped:
            events.queue_dropped += dropped
            self.stats.add("dropped", f"queue_full_{self.config.queue.drop_policy}", len(dropped))

    def _widening(self) -> float:
        """Factor on the keyframe spacing: 1, plus backlog_widening per keyframe whose edge a busy worker has not
        measured yet. A pipeline with no worker (scans only) never widens."""
        backlog = len(self.edges) if self._worker_busy and self.edges is not None else 0
        return 1.0 + self.config.keyframe.backlog_widening * backlog

    def _drop_scan(self, events: ScanEvents, stamp: float, reason: str) -> ScanEvents:
        events.dropped.append((stamp, reason))
        self.stats.add("dropped", reason)
        return events

    # ---- worker thread -----------------------------------------------------------------------------------

    def verify_pending(
        self, max_items: int | None = None, timeout: float | None = 0.0, pause: Callable[[], None] | None = None
    ) -> list[LoopEvent]:
        """Measure the new keyframes' edges, then verify up to `max_items` queued candidates (waiting up to `timeout`
        s for the first, or until a new keyframe waits for its edge); return their events, each followed by those of
        earlier loops it made the pose graph revoke. `pause()` is called between a pair's encoding and its
        registration (the node waits there while its odometry is behind)."""
        with self._busy():
            self.measure_edges()
        events, taken = [], 0
        while max_items is None or taken < max_items:
            candidate = self.queue.get(timeout if not taken else 0.0)
            if candidate is None:
                break
            taken += 1
            with self._busy():
                outcome = self._verify(candidate, pause)
            if outcome.event is not None:
                events += [outcome.event, *outcome.revoked]
        return events

    @contextlib.contextmanager
    def _busy(self):
        """The worker is at work, not waiting: keyframes that wait for it meanwhile widen the spacing."""
        self._worker_busy = True
        try:
            yield
        finally:
            self._worker_busy = False

    def verify_pair(
        self, source_id: int, target_id: int, init_T_target_source: np.ndarray | None = None
    ) -> PairOutcome:
        """Verify two stored keyframes now (service request): skips the search, not the checks."""
        if source_id == target_id:
            return PairOutcome(False, f"source and target are the same keyframe {source_id}")
        return self._verify(Candidate(source_id, target_id, float("nan"), True, init_T_target_source))

    def _verify(self, candidate: Candidate, pause: Callable[[], None] | None = None) -> PairOutcome:
        """The candidate's LoopEvent (and the earlier loops it revoked), or why the pair could not be verified;
        `pause()` between the encoding and the registration."""
        self.measure_edges()  # 0. the edges the acceptance compares with
        pair, problem = self.pair(candidate)  # 1. still to verify? the keyframes, the prior and the odometry
        if pair is None:
            return PairOutcome(False, problem)
        source, target = pair.source, pair.target
        try:
            # 2. Encode each keyframe once (both at once); the cache makes every later pair with it cheap.
            run_both(lambda: self.encode_keyframe(source), lambda: self.encode_keyframe(target))
        except Exception as error:  # one failing pair (e.g. too few points) must not stop the mapping
            verification, decision = None, verification_failed(error)
        else:
            if pause is not None:
                pause()
            # 3. Register, outside the lock: the scan thread keeps running meanwhile. Both hypotheses: the
            #    global estimate, and ICP from the prior for when the global one finds too little (not for a
            #    pair retrieved by appearance, or of another session: the prior is no guide there).
            use_prior = (
                self.prior_verifier is not None
                and self.config.acceptance.prior_hypothesis
                and candidate.origin != "place_recognition"
                and self.sessions.same(source.id, target.id)
            )
            with self.stats.time("verify"):
                verification, decision = verify_and_decide(
                    self.verifier,
                    source,
                    target,
                    pair.init_T_target_source,
                    pair.T_odometry,
                    pair.path_length,
                    self.config.acceptance,
                    self.prior_verifier if use_prior else None,
                )
        # 4. Accepted: a loop edge in the pose graph, unless the graph finds it inconsistent.
        return self.record_verified(candidate, pair, verification, decision)

    # ---- sessions ----------------------------------------------------------------------------------------

    def start_session(self) -> int:
        """The next scans are a new drive in its own odometry frame (e.g. after loading a saved map); returns
        the session's index. Its first scan becomes a keyframe; odometry starts afresh."""
        with self._scan_lock, self._lock:
            self._restart_odometry()
            return self._new_session()

    def _restart_odometry(self) -> None:
        self.odometry.close()
        self.odometry = OdometrySource(self.config.odometry)
        self._new_timelines()  # e.g. the next bag's stamps start earlier

    def _new_session(self, T_map_odom: np.ndarray | None = None) -> int:
        """begin_session, with no deskewing across its start."""
        self._motion.clear()
        return self.begin_session(T_map_odom)

    def _new_timelines(self) -> None:
        self.scan_timeline = StampTimeline(self.config.scan)
        # odometry may come a little out of order (the buffer sorts it): by what a scan interpolates across
        self.odometry_timeline = StampTimeline(self.config.scan, reorder=self.config.odometry.max_stamp_gap)
        self._watch = OdometryWatch(self.config.odometry)  # says when KISS-ICP lost its track; knows the scan period

    # ---- state -------------------------------------------------------------------------------------------

    def T_map_input_odom(self) -> np.ndarray:
        """map -> the odometry frame the inputs come in (for /tf): T_map_odom, and the offset of an odometry
        continued from a relocalization (continue_odometry)."""
        offset = getattr(self.odometry, "T_saved_odom_odom", None)
        return self.T_map_odom() if offset is None else self.T_map_odom() @ offset

    def reconfigure(self, config: MappingConfig) -> None:
        """Apply new keyframe/loop/acceptance/queue values at runtime; pose_graph and odometry need a restart."""
        for fixed in ("pose_graph", "odometry"):
            if getattr(config, fixed) != getattr(self.config, fixed):
                raise ConfigError(f"{fixed}.* parameters cannot change at runtime; restart with the new values")
        with self._lock:
            self.config = config
            self.keyframes.config, self.search.config = config.keyframe, config.loop
            self.scan_timeline.config = self.odometry_timeline.config = config.scan
            self.queue.config = config.queue

    @classmethod
    def load(
        cls,
        directory: str | Path,
        verifier: Verifier,
        encoder: Encoder | None = None,
        config: MappingConfig | None = None,
        prior_verifier: Verifier | None = None,
    ) -> LoopClosurePipeline:
        """A pipeline holding what `save` wrote, with the saved config unless one is given."""
        arguments = {"verifier": verifier, "encoder": encoder, "prior_verifier": prior_verifier}
        return storage.load_pipeline(cls, Path(directory), config, arguments)
