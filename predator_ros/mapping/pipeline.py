"""The loop-closure pipeline shared by the ROS node and the offline replay.

Two entry points, meant for two threads:
  process_scan()   scan thread:   odometry -> keyframe? -> deskew -> pose-graph node -> candidates -> queue
  verify_pending() worker thread: new keyframes' edges by ICP -> queue -> encode once -> verify -> accept?
                                  -> loop edge -> event
Shared state (keyframes, trajectory, loops) is guarded by one lock, held only for bookkeeping;
odometry, voxelisation, encoding, registration and graph optimisation run outside it.

Multi-session maps: `start_session` (after loading a saved map) begins a drive in its own odometry
frame. Keyframes of different sessions share no frame until the pose graph ties them, so the first
candidates between sessions come from place recognition only; once a loop has tied the session to
the map, the radius search covers the earlier sessions' keyframes too. Pairs of two sessions are
verified prior-free (no ICP from a prior that does not exist).
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from predator_ros.geometry.deskew import NO_MOTION_YET, NOT_DESKEWED, deskew_by_last_step
from predator_ros.geometry.transforms import invert
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.acceptance import verification_failed, verify_and_decide
from predator_ros.mapping.candidates import Candidate, CandidateSearch, far_back, merge
from predator_ros.mapping.config import ConfigError, MappingConfig
from predator_ros.mapping.events import LoopEvent, PairOutcome, ScanEvents, VerificationResult, loop_event
from predator_ros.mapping.keyframes import Keyframe, KeyframeBuffer
from predator_ros.mapping.odometry import MatchedScan, OdometrySource, Released
from predator_ros.mapping.odometry_edges import OdometryEdges
from predator_ros.mapping.place_recognition import place_recognition
from predator_ros.mapping.pose_graph import PoseGraph
from predator_ros.mapping.scan_checks import RESTART, StampTimeline, checked_points
from predator_ros.mapping.stats import MappingStats
from predator_ros.mapping.verification_queue import VerificationQueue
from predator_ros.registration.concurrency import run_both

# verifier(source, target, init_T_target_source) -> result with the VerificationResult fields.
# A global verifier ignores init; a local one (ICP) starts there.
Verifier = Callable[[Keyframe, Keyframe, np.ndarray], VerificationResult]
# encoder(keyframe) -> opaque encoding cached on the keyframe (e.g. PredatorRegistration.encode of its cloud).
Encoder = Callable[[Keyframe], Any]
# Keyframes whose edge ICP has not measured yet before the scan thread measures the oldest itself (bounded memory
# when nothing calls verify_pending; a node's worker keeps it near 0).
EDGE_BACKLOG = 20


class _PendingEdge(NamedTuple):
    keyframe_id: int
    cloud: np.ndarray
    T_odom_base: np.ndarray
    first_of_session: bool


class LoopClosurePipeline:
    def __init__(
        self,
        config: MappingConfig,
        verifier: Verifier,
        encoder: Encoder | None = None,
        prior_verifier: Verifier | None = None,
    ):
        """`verifier` registers candidate pairs; `prior_verifier`, a local method, adds the from-prior
        hypothesis next to a global verifier's (acceptance.prior_hypothesis)."""
        self.config = config  # validated when built, immutable
        self.verifier, self.encoder, self.prior_verifier = verifier, encoder, prior_verifier
        self.keyframes = KeyframeBuffer(config.keyframe)
        self.search = CandidateSearch(config.loop)
        self.places = place_recognition(config.loop, config.keyframe.max_clouds)  # None: radius search only
        self.queue = VerificationQueue(config.queue)
        self.pose_graph = PoseGraph(config.pose_graph) if config.pose_graph.enabled else None
        measured = self.pose_graph is not None and config.pose_graph.odometry_edges == "icp"
        self.odometry_edges = OdometryEdges(config.pose_graph) if measured else None
        self._pending_edges: deque[_PendingEdge] = deque()  # keyframes whose edge is still the odometry motion
        self._edge_lock = threading.Lock()  # edges are measured one at a time, in keyframe order
        self.odometry = OdometrySource(config.odometry)
        self._new_timelines()
        self.stats = MappingStats()
        self.loops: list[LoopEvent] = []  # accepted loops, in acceptance order
        self.session_starts = [0]  # first keyframe id of each session (start_session)
        self._session_fresh = False  # the next keyframe is the first of a new session
        self._posed: deque[tuple[float, np.ndarray]] = deque(maxlen=3)  # the last scans' (stamp, T_odom_base)
        self._worker_busy = False  # verify_pending is measuring edges or verifying, not waiting for work
        self._lock = threading.RLock()  # shared state
        self._scan_lock = threading.Lock()  # scan-path calls in turn: odometry and keyframes are sequential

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
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            return self._drop_scan(events, stamp, "bad_shape")
        if point_times is not None:
            point_times = np.asarray(point_times, dtype=float).reshape(-1)
            if len(point_times) != len(points):
                return self._drop_scan(events, stamp, "bad_point_times")
            points = np.column_stack([points, point_times])  # the times follow their points through the checks
        if not np.isfinite(stamp):
            return self._drop_scan(events, stamp, "bad_stamp")
        points, problem = checked_points(points, self.config.scan)
        if problem:
            return self._drop_scan(events, stamp, problem)
        previous, timeline = self.scan_timeline.newest, self.scan_timeline.check(stamp)
        if timeline == RESTART:  # odometry of the old timeline cannot continue into this one
            events.timeline_restart = (previous, stamp, self.start_session())
            self.scan_timeline.check(stamp)  # the first stamp of the new session's timeline
            self.stats.add("counts", "timeline_restarts")
        elif timeline:
            return self._drop_scan(events, stamp, timeline)
        with self._scan_lock:
            with self.stats.time("odometry"):
                released = self.odometry.scan(stamp, points, T_odom_base)
            self._process_released(released, events)
        self.measure_edges(max_pending=EDGE_BACKLOG)  # outside the scan lock: odometry is not held up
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
        self.measure_edges(max_pending=EDGE_BACKLOG)
        return events

    def _process_released(self, released: Released, events: ScanEvents) -> None:
        for stamp, reason in released.dropped:
            self._drop_scan(events, stamp, reason)
        for scan in released.matched:
            self._process_posed_scan(scan, events)

    def _process_posed_scan(self, scan: MatchedScan, events: ScanEvents) -> None:
        events.scans_processed += 1
        self._posed.append((scan.stamp, scan.T_odom_base))  # their motion deskews the scan
        # 1. Keyframe? Only when the base moved or turned enough since the last one; further while keyframes wait
        #    for a busy worker (keyframe.backlog_widening).
        with self._lock:
            session_start = self._session_fresh
            widening = self._widening()
            if not (session_start or self.keyframes.should_add(scan.T_odom_base, widening)):
                if widening > 1.0 and self.keyframes.should_add(scan.T_odom_base):
                    self.stats.add("counts", "keyframes_deferred_worker_busy")
                return
            self._session_fresh = False
        points = self._deskewed(scan)
        if points is None:  # the next scan that moved enough is the keyframe instead
            self._session_fresh = session_start
            return
        with self.stats.time("voxelise"):
            cloud = voxel_downsample(points, self.config.keyframe.voxel_size)
        place = None
        if self.places is not None:  # every keyframe is described, also those whose search is suppressed
            with self._lock:
                self.places.catch_up(self.keyframes, self.keyframes.next_id)  # after a load: the stored ones first
            with self.stats.time("place_recognition"):
                place = self.places.describe(self.keyframes.next_id, scan.T_odom_base, cloud)
        with self._lock:
            keyframe, evictions = self.keyframes.add(scan.stamp, scan.T_odom_base, cloud, voxelise=False)
            if self.places is not None:
                self.places.add(keyframe.id, place)
            self._record_evictions(evictions, events)
            events.keyframes.append(keyframe)
            self.stats.add("counts", "keyframes")
            # 2. Pose graph: a node with an odometry edge from the previous keyframe, re-measured by ICP later, off
            #    this thread (measure_edges).
            if self.pose_graph is not None:
                self.pose_graph.add_keyframe(keyframe.id, scan.T_odom_base)
            if self.odometry_edges is not None:
                self._pending_edges.append(_PendingEdge(keyframe.id, cloud, scan.T_odom_base, session_start))
                self.queue.wake()  # an idle worker measures it now, so only a busy one leaves it waiting
            # 3. Candidates: earlier keyframes nearby, far enough back, unless a loop was just closed here
            #    (then, in a session tied to the map, only earlier sessions' places that loop did not close).
            earlier_session = np.arange(keyframe.id + 1) < self.session_starts[-1]
            tied = earlier_session.any() and self.session_T_map_odom(len(self.session_starts) - 1) is not None
            suppressed = self.search.suppressed(keyframe.id)
            if suppressed:
                events.suppressed += 1
                self.stats.add("counts", "suppressed")
                if not tied:
                    return
            with self.stats.time("candidates"):
                positions, stamps, travelled, has_cloud = (
                    self.positions(),
                    self.keyframes.stamps,
                    self.keyframes.travelled,
                    self.keyframes.has_cloud(),
                )
                radius_targets = has_cloud & ~earlier_session
                if tied:
                    # A loop tied this session to the map: positions are comparable now, so earlier sessions'
                    # keyframes nearby are candidates too (far back in travel and time by construction).
                    radius_targets = has_cloud
                candidates = self.search.find(
                    keyframe.id, positions, stamps, travelled, radius_targets, earlier_session if tied else None
                )
                if self.places is not None:  # and keyframes that look alike, wherever drift or a load put them
                    allowed = (
                        far_back(keyframe.id, stamps, travelled, self.config.loop) | earlier_session[: keyframe.id]
                    ) & has_cloud[: keyframe.id]
                    candidates = merge(
                        candidates, self.places.find(keyframe.id, place, allowed, positions, self.config.loop)
                    )
                if suppressed:
                    candidates = [c for c in candidates if self._other_session_open(c)]
        # 4. Queue them for the verifier thread; the queue is bounded and says what it dropped.
        self.stats.add("counts", "candidates", len(candidates))
        for candidate in candidates:
            dropped = self.queue.put(candidate)
            events.candidates.append(candidate)
            if dropped:
                events.queue_dropped += dropped
                self.stats.add("dropped", f"queue_full_{self.config.queue.drop_policy}", len(dropped))

    def _deskewed(self, scan: MatchedScan) -> np.ndarray | None:
        """The scan's points (N, 3), deskewed when they came with times, by the motion of the last step (constant
        velocity); as they are without times, and counted as not_deskewed when the times span over
        scan.max_sweep_s or a gap in the scans hides the motion. None (no keyframe from this scan) when it is
        smeared and cannot be deskewed: counted as no_motion_yet for the first two scans, whose motion is not known
        (a smeared first keyframe put loops to it 1-2 m off), as turning when the turn rate changed too fast
        (scan.max_turn_error)."""
        points, c = scan.payload, self.config
        if points.shape[1] == 3:
            return points
        if np.ptp(points[:, 3]) > c.scan.max_sweep_s:
            self.stats.add("counts", NOT_DESKEWED)
            return points[:, :3]
        if len(self._posed) < 3:
            self.stats.add("counts", NO_MOTION_YET)
            return None
        with self.stats.time("deskew"):
            deskewed, outcome = deskew_by_last_step(
                points[:, :3],
                points[:, 3],
                [T_odom_base for _, T_odom_base in self._posed],
                [stamp for stamp, _ in self._posed],
                c.odometry.max_stamp_gap,
                c.scan.max_turn_error,
            )
        self.stats.add("counts", outcome)
        return deskewed

    def _widening(self) -> float:
        """Factor on the keyframe spacing: 1, plus backlog_widening per keyframe whose edge a busy worker has not
        measured yet. A pipeline with no worker (scans only) never widens."""
        backlog = len(self._pending_edges) if self._worker_busy else 0
        return 1.0 + self.config.keyframe.backlog_widening * backlog

    def _drop_scan(self, events: ScanEvents, stamp: float, reason: str) -> ScanEvents:
        events.dropped.append((stamp, reason))
        self.stats.add("dropped", reason)
        return events

    def _record_evictions(self, evictions, events: ScanEvents | None = None) -> None:
        self.stats.add_all("evictions", (e.what for e in evictions))
        if events is not None:
            events.evictions += evictions

    # ---- worker thread -----------------------------------------------------------------------------------

    def verify_pending(self, max_items: int | None = None, timeout: float | None = 0.0) -> list[LoopEvent]:
        """Measure the new keyframes' edges, then verify up to `max_items` queued candidates (waiting up to `timeout`
        s for the first, or until a new keyframe waits for its edge); return their events, each followed by those of
        earlier loops it made the pose graph revoke."""
        with self._busy():
            self.measure_edges()
        events, taken = [], 0
        while max_items is None or taken < max_items:
            candidate = self.queue.get(timeout if not taken else 0.0)
            if candidate is None:
                break
            taken += 1
            with self._busy():
                outcome = self._verify(candidate)
            if not isinstance(outcome, str):
                events += outcome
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
        outcome = self._verify(Candidate(source_id, target_id, float("nan"), True, init_T_target_source))
        if isinstance(outcome, str):
            return PairOutcome(False, outcome)
        return PairOutcome(True, outcome[0].reason, outcome[0], outcome[1:])

    def measure_edges(self, max_pending: int = 0) -> None:
        """Re-measure the odometry edges of new keyframes by ICP (pose_graph.odometry_edges 'icp'), oldest first,
        until at most `max_pending` wait. The worker does it before each verification, so acceptance judges
        against measured edges; the scan thread only when more than EDGE_BACKLOG wait."""
        with self._lock:  # the scan thread must not wait for the worker's edges when the backlog is short
            if len(self._pending_edges) <= max_pending:
                return
        with self._edge_lock:
            while True:
                with self._lock:
                    if len(self._pending_edges) <= max_pending:
                        return
                    pending = self._pending_edges.popleft()
                if pending.first_of_session:
                    self.odometry_edges.reset()
                with self.stats.time("odometry_edge"):
                    edge = self.odometry_edges.measure(pending.cloud, pending.T_odom_base)
                if edge is None:
                    continue
                self.stats.add("counts", f"edges_{edge.source}")
                if edge.source == "icp":
                    self.pose_graph.replace_edge(pending.keyframe_id, edge.T_previous_current)
                    with self._lock:
                        self.search.positions_changed(pending.keyframe_id)

    def _verify(self, candidate: Candidate) -> list[LoopEvent] | str:
        """[its LoopEvent, revoked earlier loops...], or the reason (str) why the pair could not be verified."""
        self.measure_edges()  # 0. the edges the acceptance compares with
        with self._lock:
            # 1. A loop accepted since this candidate was queued already closed this place.
            if (
                not candidate.external
                and self.search.suppressed(candidate.source_id, candidate.target_id)
                and not self._other_session_open(candidate)
            ):
                self.stats.add("dropped", "suppressed_after_loop")
                return "suppressed after a recent loop"
            source, target = (self.keyframes.lookup(i) for i in (candidate.source_id, candidate.target_id))
            if not (source.ok and target.ok):
                if not candidate.external:
                    self.stats.add("dropped", "evicted_before_verification")
                return source.reason or target.reason
            # Snapshots: a concurrent eviction must not pull the cloud from under the verifier.
            source, target = dataclasses.replace(source.keyframe), dataclasses.replace(target.keyframe)
            poses, travelled = self.positions(full=True), self.keyframes.travelled
            init = candidate.init_T_target_source
            init = invert(poses[target.id]) @ poses[source.id] if init is None else np.asarray(init, dtype=float)
            T_odometry = self.odometry_between(source.id, target.id)
            path_length = abs(travelled[source.id] - travelled[target.id])
        try:
            # 2. Encode each keyframe once (both at once); the cache makes every later pair with it cheap.
            run_both(lambda: self._ensure_encoded(source), lambda: self._ensure_encoded(target))
        except Exception as error:  # one failing pair (e.g. too few points) must not stop the mapping
            verification, decision = None, verification_failed(error)
        else:
            # 3. Register, outside the lock: the scan thread keeps running meanwhile. Both hypotheses: the
            #    global estimate, and ICP from the prior for when the global one finds too little (not for a
            #    pair retrieved by appearance, or of another session: the prior is no guide there).
            use_prior = (
                self.prior_verifier is not None
                and self.config.acceptance.prior_hypothesis
                and candidate.origin != "place_recognition"
                and self.same_session(source.id, target.id)
            )
            with self.stats.time("verify"):
                verification, decision = verify_and_decide(
                    self.verifier,
                    source,
                    target,
                    init,
                    T_odometry,
                    path_length,
                    self.config.acceptance,
                    self.prior_verifier if use_prior else None,
                )
        # 4. Accepted: a loop edge in the pose graph, unless the graph finds it inconsistent.
        event = loop_event(
            candidate, source, target, verification, decision, self.config.keyframe.voxel_size, self.T_map_odom()
        )
        self.stats.add("counts", "verified")
        revoked = self.add_loop(event) if decision.accepted else []
        self.stats.add("counts", "accepted" if event.accepted else "rejected")
        self.stats.add_all("rejected", event.failed)
        return [event, *revoked]

    def _ensure_encoded(self, keyframe: Keyframe) -> None:
        if self.encoder is None or keyframe.encoding is not None:
            return
        with self.stats.time("encode"):
            keyframe.encoding = self.encoder(keyframe)
        with self._lock:
            if self.keyframes.lookup(keyframe.id).ok:  # it may have been evicted while encoding
                self._record_evictions(self.keyframes.set_encoding(keyframe.id, keyframe.encoding))

    def add_loop(self, event: LoopEvent, *, optimize: bool = True) -> list[LoopEvent]:
        """Record an accepted loop: pose-graph edge (optimised when due), history, search suppression.

        The graph may reject it (then `event` ends rejected) or an earlier loop that the new one
        contradicts: those earlier events are marked `revoked` and returned, to be reported again."""
        rejected = []
        if self.pose_graph is not None:
            with self.stats.time("pose_graph"):
                update = self.pose_graph.add_loop(
                    event.source_id, event.target_id, event.T_target_source, optimize=optimize
                )
            event.graph_optimized, event.T_map_odom = update.optimized, self.pose_graph.T_map_odom()
            rejected = update.rejected
        with self._lock:
            self.loops.append(event)
            revoked = self._reject_graph_outliers(rejected, event)
            if event.accepted and not event.external:
                self.search.loop_accepted(event.source_id, event.target_id)
            if event.graph_optimized:
                self.search.positions_changed()
        return [loop for loop in revoked if loop is not event]

    def _reject_graph_outliers(self, edges, new_event: LoopEvent | None = None) -> list[LoopEvent]:
        """Mark the loops of the graph's rejected edges rejected, drop them from the history; return them."""
        rejected = {(edge.source_id, edge.target_id) for edge in edges}
        revoked = [loop for loop in self.loops if (loop.source_id, loop.target_id) in rejected]
        for loop in revoked:
            loop.reject_by_pose_graph(revoked=loop is not new_event)
            if loop.revoked:  # accepted earlier, so counted as accepted then
                self.stats.add("counts", "revoked")
                self.stats.add("rejected", "pose_graph")
        self.loops = [loop for loop in self.loops if loop.accepted]
        return revoked

    # ---- sessions ----------------------------------------------------------------------------------------

    def start_session(self) -> int:
        """The next scans are a new drive in its own odometry frame (e.g. after loading a saved map); returns
        the session's index. Its first scan becomes a keyframe; odometry starts afresh."""
        with self._scan_lock, self._lock:
            if self.keyframes.next_id > self.session_starts[-1]:  # an empty session is just replaced
                self.session_starts.append(self.keyframes.next_id)
            self._session_fresh = True
            self._posed.clear()
            self.odometry.close()
            self.odometry = OdometrySource(self.config.odometry)
            self._new_timelines()  # e.g. the next bag's stamps start earlier
            if self.places is not None:  # local maps never stack keyframes of two odometry frames
                self.places.start_session(self.keyframes, self.keyframes.next_id)
            if self.pose_graph is not None:
                self.pose_graph.start_session()
            return len(self.session_starts) - 1

    def _new_timelines(self) -> None:
        self.scan_timeline = StampTimeline(self.config.scan)
        # odometry may come a little out of order (the buffer sorts it): by what a scan interpolates across
        self.odometry_timeline = StampTimeline(self.config.scan, reorder=self.config.odometry.max_stamp_gap)

    def _other_session_open(self, candidate: Candidate) -> bool:
        """A candidate into an earlier session at a place the newest loops did not close: kept right after a
        loop (a place of another drive is not the place just closed)."""
        return not self.same_session(candidate.source_id, candidate.target_id) and not self.search.closed_recently(
            candidate.target_id
        )

    def session_of(self, keyframe_id: int) -> int:
        return int(np.searchsorted(self.session_starts, keyframe_id, side="right")) - 1

    def same_session(self, a: int, b: int) -> bool:
        return self.session_of(a) == self.session_of(b)

    def session_T_map_odom(self, session: int) -> np.ndarray | None:
        """Session `session`'s odometry frame in the map frame (session 0's); None until a loop ties them."""
        if session == 0:
            return np.eye(4)
        return self.pose_graph.session_T_map_odom(session) if self.pose_graph is not None else None

    # ---- state -------------------------------------------------------------------------------------------

    def positions(self, full: bool = False) -> np.ndarray:
        """Best pose estimate of every keyframe: loop-corrected T_map_base with a pose graph, else odometry.
        (N, 3) positions, or (N, 4, 4) poses when `full`."""
        with self._lock:
            poses = self.pose_graph.poses() if self.pose_graph is not None else self.keyframes.poses
            return poses if full else poses[:, :3, 3]

    def odometry_between(self, source_id: int, target_id: int) -> np.ndarray:
        """T_target_source as odometry predicts it, before any loop: the pose graph's odometry edges chained (the
        ICP-measured ones included, pose_graph.odometry_edges), or the odometry poses without a pose graph."""
        if self.pose_graph is not None:
            return self.pose_graph.dead_reckoned(source_id, target_id)
        with self._lock:
            poses = self.keyframes.poses
            return invert(poses[target_id]) @ poses[source_id]

    def path(self) -> tuple[np.ndarray, np.ndarray]:
        """(stamps (N,), T_map_base (N, 4, 4)) of every keyframe, taken together (for ~/path)."""
        with self._lock:
            return self.keyframes.stamps.copy(), np.array(self.positions(full=True))

    def T_map_odom(self) -> np.ndarray:
        """map -> odom correction for /tf (identity without a pose graph or before the first loop)."""
        return self.pose_graph.T_map_odom() if self.pose_graph is not None else np.eye(4)

    def optimize(self) -> None:
        """Optimise the pose graph now (e.g. at the end of a replay when optimize_every > 1)."""
        self.measure_edges()
        if self.pose_graph is not None and self.pose_graph.loop_count:
            rejected = self.pose_graph.optimize()
            with self._lock:
                self._reject_graph_outliers(rejected)
                self.search.positions_changed()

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

    def save(self, directory: str | Path, T_world_base: np.ndarray | None = None) -> Path:
        """Write keyframes (clouds as .npy), poses and accepted loop edges (JSON) to `directory`; with
        `T_world_base` (N, 4, 4 by keyframe id, NaN where unknown), the ground truth kept for evaluation."""
        from predator_ros.mapping import storage

        self.measure_edges()
        with self._lock:
            state = storage.snapshot(self)
        return storage.write(state, Path(directory), T_world_base)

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
        from predator_ros.mapping.storage import load_pipeline

        pipeline = load_pipeline(cls, Path(directory), verifier, encoder, config)
        pipeline.prior_verifier = prior_verifier
        return pipeline
