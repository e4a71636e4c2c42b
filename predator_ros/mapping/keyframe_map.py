"""The map a LoopClosurePipeline builds and its callers read: keyframes, pose graph, accepted loops and
sessions, under one lock that is held only for bookkeeping.

KeyframeMap is the state half of the pipeline (pipeline.py, the recipe half, derives from it): the node,
the replay, the relocalizer, storage and the services read the map through these methods, never through
its lock.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert
from predator_ros.mapping import storage
from predator_ros.mapping.candidates import Candidate, CandidateSearch, gather
from predator_ros.mapping.config import MappingConfig
from predator_ros.mapping.events import LoopEvent, PairOutcome, ScanEvents, VerificationResult, loop_event
from predator_ros.mapping.keyframes import Keyframe, KeyframeBuffer
from predator_ros.mapping.odometry_edges import EdgeBacklog
from predator_ros.mapping.place_recognition import PlaceRecognition, place_recognition
from predator_ros.mapping.pose_graph import PoseGraph
from predator_ros.mapping.sessions import Sessions
from predator_ros.mapping.stats import MappingStats

# verifier(source, target, init_T_target_source) -> result with the VerificationResult fields.
# A global verifier ignores the initial guess; a local one (ICP) starts there.
Verifier = Callable[[Keyframe, Keyframe, np.ndarray], VerificationResult]
# encoder(keyframe) -> opaque encoding cached on the keyframe (e.g. PredatorRegistration.encode of its cloud).
Encoder = Callable[[Keyframe], Any]


class Pair(NamedTuple):
    """A candidate pair ready to verify: copies of both keyframes, and what the acceptance compares with."""

    source: Keyframe
    target: Keyframe
    init_T_target_source: np.ndarray  # the caller's prior, else the loop-corrected poses'
    T_odometry: np.ndarray  # T_target_source as odometry predicts it (odometry_between)
    path_length: float  # travelled between the two (m)


class KeyframeMap:
    def __init__(self, config: MappingConfig, encoder: Encoder | None = None):
        """`encoder(keyframe)`: its encoding, cached on the keyframe (None: the verifier needs none)."""
        self.config = config  # validated when built, immutable
        self.encoder = encoder
        self.keyframes = KeyframeBuffer(config.keyframe)
        self.search = CandidateSearch(config.loop)
        self.places = place_recognition(config.loop, config.keyframe.max_clouds)  # None: radius search only
        self.pose_graph = PoseGraph(config.pose_graph) if config.pose_graph.enabled else None
        self.stats = MappingStats()
        self.sessions = Sessions(self.pose_graph)
        self.loops: list[LoopEvent] = []  # accepted loops, in acceptance order
        measured = self.pose_graph is not None and config.icp_edges
        self.edges = EdgeBacklog(config.pose_graph, self.stats, self._edge_measured) if measured else None
        self._lock = threading.RLock()  # shared state

    # ---- keyframes ---------------------------------------------------------------------------------------

    def _record_evictions(self, evictions, events: ScanEvents | None = None) -> None:
        self.stats.add_all("evictions", (e.what for e in evictions))
        if events is not None:
            events.evictions += evictions

    def keyframe_due(self, T_odom_base: np.ndarray, widening: float = 1.0) -> bool | None:
        """None unless the base moved or turned enough since the last keyframe (the spacing times `widening`), or
        a session starts; else whether the new keyframe is the first of a session."""
        with self._lock:
            session_start = self.sessions.fresh
            if not (session_start or self.keyframes.should_add(T_odom_base, widening)):
                if widening > 1.0 and self.keyframes.should_add(T_odom_base):
                    self.stats.add("counts", "keyframes_deferred_worker_busy")
                return None
            self.sessions.fresh = False
            return session_start

    def describe(self, T_odom_base: np.ndarray, cloud: np.ndarray):
        """The place recognition handle of the next keyframe (None without place recognition); every keyframe is
        described, also those whose search is suppressed."""
        if self.places is None:
            return None
        with self._lock:
            self.places.catch_up(self.keyframes, self.keyframes.next_id)  # after a load: the stored ones first
        with self.stats.time("place_recognition"):
            return self.places.describe(self.keyframes.next_id, T_odom_base, cloud)

    def add_keyframe(self, stamp: float, T_odom_base: np.ndarray, cloud: np.ndarray, place, events: ScanEvents):
        """Store a new keyframe (`cloud` voxelised, `place` from describe) and its pose-graph node, whose edge is
        the odometry motion; returns it."""
        with self._lock:
            keyframe, evictions = self.keyframes.add(stamp, T_odom_base, cloud, voxelise=False)
            if self.places is not None:
                self.places.add(keyframe.id, place)
            self._record_evictions(evictions, events)
            events.keyframes.append(keyframe)
            self.stats.add("counts", "keyframes")
            if self.pose_graph is not None:
                matched = self.config.odometry.source == "kiss_icp"  # its motion is scan-to-map ICP
                self.pose_graph.add_keyframe(keyframe.id, T_odom_base, matched=matched)
            return keyframe

    def candidates(self, keyframe_id: int, place, suppressed: bool) -> list[Candidate]:
        """The new keyframe's loop candidates (candidates.gather; `place` from describe); when `suppressed`, just
        after a loop, only those into an earlier session at a place the loop did not close."""
        with self._lock, self.stats.time("candidates"):
            return gather(
                keyframe_id,
                place,
                self.positions(),
                self.keyframes,
                self.search,
                self.places,
                self.sessions,
                self.config.loop,
                suppressed,
            )

    def pair(self, candidate: Candidate) -> tuple[Pair | None, str]:
        """(the pair to verify, "") or (None, why not): a loop accepted since the candidate was queued already
        closed its place, or a keyframe is gone. The keyframes are copies: a concurrent eviction must not pull a
        cloud from under the verifier."""
        with self._lock:
            if (
                not candidate.external
                and self.search.suppressed(candidate.source_id, candidate.target_id)
                and not self.sessions.open_elsewhere(candidate, self.search)
            ):
                self.stats.add("dropped", "suppressed_after_loop")
                return None, "suppressed after a recent loop"
            (source, source_problem), (target, target_problem) = (
                self.stored_copy(i) for i in (candidate.source_id, candidate.target_id)
            )
            if source is None or target is None:
                if not candidate.external:
                    self.stats.add("dropped", "evicted_before_verification")
                return None, source_problem or target_problem
            poses, travelled = self.positions(full=True), self.keyframes.travelled
            init = candidate.init_T_target_source
            init = invert(poses[target.id]) @ poses[source.id] if init is None else np.asarray(init, dtype=float)
            T_odometry = self.odometry_between(source.id, target.id)
            return Pair(source, target, init, T_odometry, abs(travelled[source.id] - travelled[target.id])), ""

    def stored_copy(self, keyframe_id: int) -> tuple[Keyframe | None, str]:
        """(a copy of the stored keyframe with its cloud, ""), or (None, why there is none)."""
        with self._lock:
            lookup = self.keyframes.lookup(keyframe_id)
            return (dataclasses.replace(lookup.keyframe), "") if lookup.ok else (None, lookup.reason)

    def encode_keyframe(self, keyframe: Keyframe) -> None:
        """Encode `keyframe` (a stored one, or its copy) unless it is; the encoding is cached on the stored
        keyframe too, so every later pair with it is cheap. Raises what the encoder raised."""
        if self.encoder is None or keyframe.encoding is not None:
            return
        with self.stats.time("encode"):
            keyframe.encoding = self.encoder(keyframe)
        with self._lock:
            if self.keyframes.lookup(keyframe.id).ok:  # it may have been evicted while encoding
                self._record_evictions(self.keyframes.set_encoding(keyframe.id, keyframe.encoding))

    def index_stored(self, places: PlaceRecognition) -> tuple[np.ndarray, np.ndarray]:
        """Catch `places` (e.g. a relocalizer's own index) up with the stored keyframes; return, taken with it,
        which keyframes hold a cloud (N,) and their T_map_base (N, 4, 4)."""
        with self._lock:
            places.catch_up(self.keyframes, self.keyframes.next_id)
            return self.keyframes.has_cloud(), self.positions(full=True)

    def measure_edges(self, max_pending: int = 0) -> None:
        """Re-measure the odometry edges of new keyframes by ICP (pose_graph.odometry_edges 'icp'), oldest first,
        until at most `max_pending` wait. The worker does it before each verification, so acceptance judges
        against measured edges; the scan thread only when more than pipeline.EDGE_BACKLOG wait."""
        if self.edges is not None:
            self.edges.measure(max_pending)

    def _edge_measured(self, keyframe_id: int, T_previous_current: np.ndarray) -> None:
        self.pose_graph.replace_edge(keyframe_id, T_previous_current)
        with self._lock:
            self.search.positions_changed(keyframe_id)

    def record_verified(self, candidate: Candidate, pair: Pair, verification, decision) -> PairOutcome:
        """The verified pair's LoopEvent, counted; when accepted, a loop edge in the pose graph (add_loop)."""
        event = loop_event(
            candidate,
            pair.source,
            pair.target,
            verification,
            decision,
            self.config.keyframe.voxel_size,
            self.T_map_odom(),
        )
        self.stats.add("counts", "verified")
        revoked = self.add_loop(event) if decision.accepted else []
        self.stats.add("counts", "accepted" if event.accepted else "rejected")
        self.stats.add_all("rejected", event.failed)
        return PairOutcome(True, event.reason, event, revoked)

    # ---- loops --------------------------------------------------------------------------------------------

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

    def begin_session(self, T_map_odom: np.ndarray | None = None) -> int:
        """The next keyframe begins a session in an odometry frame of its own, drawn at `T_map_odom` until a loop ties
        it to the map (default: the map origin); returns the session's index."""
        with self._lock:
            session = self.sessions.start(self.keyframes.next_id)
            if self.places is not None:  # local maps never stack keyframes of two odometry frames
                self.places.start_session(self.keyframes, self.keyframes.next_id)
            if self.pose_graph is not None:
                self.pose_graph.start_session(T_map_odom)
            return session

    @property
    def session_starts(self) -> list[int]:
        """First keyframe id of each session (start_session)."""
        return self.sessions.starts

    def session_of(self, keyframe_id: int) -> int:
        return self.sessions.of(keyframe_id)

    def same_session(self, a: int, b: int) -> bool:
        return self.sessions.same(a, b)

    def session_T_map_odom(self, session: int) -> np.ndarray | None:
        """Session `session`'s odometry frame in the map frame (session 0's); None until a loop ties them."""
        return self.sessions.T_map_odom(session)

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
        """map -> odom correction (identity without a pose graph or before the first loop)."""
        return self.pose_graph.T_map_odom() if self.pose_graph is not None else np.eye(4)

    def state(self) -> dict:
        """What a save writes (storage.snapshot), taken at once; clouds by reference."""
        with self._lock:
            return storage.snapshot(self)

    def optimize(self) -> None:
        """Optimise the pose graph now (e.g. at the end of a replay when optimize_every > 1)."""
        self.measure_edges()
        if self.pose_graph is not None and self.pose_graph.loop_count:
            rejected = self.pose_graph.optimize()
            with self._lock:
                self._reject_graph_outliers(rejected)
                self.search.positions_changed()

    def save(self, directory: str | Path, T_world_base: np.ndarray | None = None) -> Path:
        """Write keyframes (clouds as .npy), poses and accepted loop edges (JSON) to `directory`; with
        `T_world_base` (N, 4, 4 by keyframe id, NaN where unknown), the ground truth kept for evaluation."""
        self.measure_edges()
        return storage.write(self.state(), Path(directory), T_world_base)
