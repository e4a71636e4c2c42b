"""Pose graph over keyframes: odometry edges between consecutive keyframes, robust loop edges.

Nodes are T_map_base of each keyframe; the first is anchored at its odometry pose. An odometry edge is the
odometry motion, or that motion re-measured by ICP against the last keyframes (odometry_edges.py); each new node is
placed from the previous one by its edge, so map and odom coincide until a measured edge or a loop moves
them apart. Loop edges are the only suspects: by default the graph is
solved with graduated non-convexity (GTSAM's GNC with a truncated-least-squares loss, odometry and
anchor as known inliers). GNC starts from the least-squares solution, where a single correct loop
after a long drift is fully taken in (the odometry chain is far more flexible than one loop edge),
and then turns non-convex step by step; an edge that stays inconsistent with odometry and the
other loops ends with weight 0 and is rejected for good, so callers can report it. The classical
M-estimators (Cauchy, Huber) remain as choices: they only bound a wrong edge's pull and never say
which edge was wrong.

Optimisation runs on a snapshot taken under the lock, so keyframes keep arriving meanwhile; those
added in the meantime are re-anchored afterwards via the new map -> odom correction.

Sessions (multi-session maps): `start_session` makes the next keyframe the first of a drive in its
own odometry frame, with no odometry edge to the keyframe before it. Its first node is that
session's free anchor: T_map_odom of the session = T_map_base @ inv(T_odom_base) of its first
keyframe. Until a loop ties the session to session 0 (the map), a gauge prior holds that node where
it is (it constrains nothing else); the first such loop moves the whole session rigidly onto the
map (so the optimiser starts near the answer, not 90 degrees off), and from then on the session is
placed by its loops alone.
"""

from __future__ import annotations

import bisect
import threading
from typing import NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert, orthonormalized
from predator_ros.mapping.config import PoseGraphConfig

GNC_INLIER_WEIGHT = 0.5  # GNC's TLS weights end at 0 or 1; anything in between is undecided


def _import_gtsam():
    try:
        import gtsam
    except ImportError as error:
        raise ImportError(
            "pose_graph.enabled needs GTSAM: pip install 'gtsam>=4.3' (or set pose_graph.enabled: false)"
        ) from error
    return gtsam


class LoopEdge(NamedTuple):
    source_id: int
    target_id: int
    T_target_source: np.ndarray


class GraphUpdate(NamedTuple):
    """What adding a loop did: whether the graph was optimised, and the loop edges it rejected."""

    optimized: bool
    rejected: list[LoopEdge]


class PoseGraph:
    def __init__(self, config: PoseGraphConfig):
        self.config = config
        self._gtsam = gtsam = _import_gtsam()
        self._lock = threading.Lock()
        self._T_odom_base: list[np.ndarray] = []
        self._edges: list[np.ndarray | None] = []  # T_previous_current of each node's odometry edge, None: none
        self._matched: list[bool] = []  # whether that edge was measured by scan matching (its rotation noise)
        self._T_chain_base: list[np.ndarray] = []  # dead reckoning: the edges chained from the session's first node
        self._T_map_base: list[np.ndarray] = []  # current estimate, the optimiser's initial values
        self._T_map_odom = np.eye(4)
        self._loops: list[LoopEdge] = []  # active loop edges; rejected ones are removed
        self.rejected: list[LoopEdge] = []
        # gtsam's Pose3 tangent is ordered (rotation, translation).
        self._odometry_noise = self._diagonal(config.odometry_sigma_rotation_deg, config.odometry_sigma_translation)
        self._matched_noise = self._diagonal(config.matched_sigma_rotation_deg, config.odometry_sigma_translation)
        self._loop_noise = self._diagonal(config.loop_sigma_rotation_deg, config.loop_sigma_translation)
        self._anchor_noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
        self._session_starts = [0]  # first keyframe id of each session

    def __len__(self) -> int:
        return len(self._T_odom_base)

    @property
    def loop_count(self) -> int:
        return len(self._loops)

    @property
    def session_starts(self) -> list[int]:
        with self._lock:
            return list(self._session_starts)

    def start_session(self, T_map_odom: np.ndarray | None = None) -> int:
        """The next keyframe starts a new session in its own odometry frame; returns the session's index.
        Until a loop ties it to the map, its odometry frame is drawn at `T_map_odom` (default: the map origin)."""
        with self._lock:
            if len(self._T_odom_base) > self._session_starts[-1]:  # an empty session is just replaced
                self._session_starts.append(len(self._T_odom_base))
            self._T_map_odom = np.eye(4) if T_map_odom is None else np.array(T_map_odom, dtype=float)
            return len(self._session_starts) - 1

    def session_of(self, keyframe_id: int) -> int:
        return bisect.bisect_right(self._session_starts, keyframe_id) - 1

    def session_T_map_odom(self, session: int) -> np.ndarray | None:
        """The session's odometry frame in the map frame (session 0's), None until a loop ties them."""
        with self._lock:
            start = self._session_starts[session]
            if start >= len(self._T_odom_base) or self._components(self._loops)[session] != 0:
                return None
            return self._T_map_base[start] @ invert(self._T_odom_base[start])

    def add_keyframe(
        self,
        keyframe_id: int,
        T_odom_base: np.ndarray,
        T_previous_current: np.ndarray | None = None,
        matched: bool = False,
    ) -> None:
        """Add the next keyframe (ids must come in order 0, 1, 2, ...) with its edge from the previous keyframe:
        `T_previous_current` when measured (odometry_edges.py), else the odometry motion; `matched`: that edge
        comes from scan matching (KISS-ICP, edge ICP; matched_sigma_rotation_deg). The new node is placed by that
        edge from the previous one, and the map -> odom correction follows it."""
        with self._lock:
            if keyframe_id != len(self._T_odom_base):
                raise ValueError(f"pose graph expects keyframe {len(self._T_odom_base)}, got {keyframe_id}")
            T_odom_base = np.array(T_odom_base, dtype=float)
            first_of_session = keyframe_id == self._session_starts[-1]
            if first_of_session:
                edge = None
            elif T_previous_current is None:
                edge = invert(self._T_odom_base[-1]) @ T_odom_base
            else:
                edge = np.array(T_previous_current, dtype=float)
            self._T_odom_base.append(T_odom_base)
            self._edges.append(edge)
            self._matched.append(matched)
            self._T_chain_base.append(T_odom_base if edge is None else self._T_chain_base[-1] @ edge)
            self._place_next()

    def _place_next(self) -> None:
        """Append the estimate of the next unplaced node (caller holds the lock): by its edge from the node before,
        or through map -> odom for a session's first; map -> odom then follows it."""
        key = len(self._T_map_base)
        edge, T_odom_base = self._edges[key], self._T_odom_base[key]
        self._T_map_base.append(self._T_map_odom @ T_odom_base if edge is None else self._T_map_base[-1] @ edge)
        self._T_map_odom = self._T_map_base[-1] @ invert(T_odom_base)

    def replace_edge(self, keyframe_id: int, T_previous_current: np.ndarray) -> None:
        """Replace a keyframe's edge by a later scan-matched measurement (odometry_edges.py runs off the scan thread):
        the nodes from it to the end of its session move with it, rigidly, in the chain and in the estimate."""
        with self._lock:
            old = self._edges[keyframe_id]
            if old is None:
                raise ValueError(f"keyframe {keyframe_id} starts a session: it has no edge to replace")
            new = np.array(T_previous_current, dtype=float)
            self._edges[keyframe_id], self._matched[keyframe_id] = new, True
            next_session = self.session_of(keyframe_id) + 1
            end = self._session_starts[next_session] if next_session < len(self._session_starts) else len(self)
            for poses in (self._T_chain_base, self._T_map_base):
                if keyframe_id < len(poses):
                    # The node itself by its new edge, not by a correction, and every moved pose projected back
                    # onto a rotation: round-off must not compound (it grew 2x per replaced edge, to a crash).
                    T_moved = orthonormalized(poses[keyframe_id - 1] @ new)
                    correction = T_moved @ invert(poses[keyframe_id])
                    tail = poses[keyframe_id + 1 : end]
                    moved = orthonormalized(correction @ np.asarray(tail)) if tail else []
                    poses[keyframe_id : keyframe_id + 1 + len(tail)] = [T_moved, *moved]
            if end == len(self._T_odom_base) == len(self._T_map_base):  # the newest node moved: map -> odom follows
                self._T_map_odom = self._T_map_base[-1] @ invert(self._T_odom_base[-1])

    def dead_reckoned(self, source_id: int, target_id: int) -> np.ndarray:
        """T_target_source by the odometry edges alone, no loop: what odometry predicts, with the measured edges'
        corrections. Meaningful within one session only."""
        with self._lock:
            return invert(self._T_chain_base[target_id]) @ self._T_chain_base[source_id]

    def edge(self, keyframe_id: int) -> np.ndarray | None:
        """T_previous_current of the keyframe's edge from the previous one (None: first of its session)."""
        with self._lock:
            edge = self._edges[keyframe_id]
            return None if edge is None else edge.copy()

    def edge_matched(self, keyframe_id: int) -> bool:
        """Whether the keyframe's edge was measured by scan matching (add_keyframe's `matched`, replace_edge)."""
        with self._lock:
            return self._matched[keyframe_id]

    def add_loop(
        self, source_id: int, target_id: int, T_target_source: np.ndarray, *, optimize: bool = True
    ) -> GraphUpdate:
        """Add a loop edge; optimise when `optimize_every` loops have gathered."""
        with self._lock:
            if not (0 <= min(source_id, target_id) and max(source_id, target_id) < len(self._T_odom_base)):
                raise ValueError(f"loop {source_id}->{target_id} refers to a keyframe not in the graph")
            edge = LoopEdge(source_id, target_id, np.array(T_target_source, dtype=float))
            self._join_sessions(edge)
            self._loops.append(edge)
            due = optimize and len(self._loops) % self.config.optimize_every == 0
        if due:
            return GraphUpdate(True, self.optimize())
        return GraphUpdate(False, [])

    def optimize(self) -> list[LoopEdge]:
        """Optimise the whole graph; return the loop edges rejected by it (removed from the graph)."""
        with self._lock:
            count, loops = len(self._T_odom_base), list(self._loops)
            graph, odometry_factors = self._factor_graph(count, loops)
            estimate = self._gtsam.Values()
            for key, T_map_base in enumerate(self._T_map_base):
                estimate.insert(key, self._gtsam.Pose3(T_map_base))
        if count == 0:
            return []
        result, weights = self._solve(graph, estimate, odometry_factors, len(loops))
        rejected = [loop for loop, weight in zip(loops, weights) if weight < GNC_INLIER_WEIGHT]
        with self._lock:
            latest = result.atPose3(count - 1).matrix()
            self._T_map_odom = latest @ invert(self._T_odom_base[count - 1])
            self._T_map_base = [result.atPose3(key).matrix() for key in range(count)]
            for _ in range(count, len(self._T_odom_base)):  # added meanwhile: placed again by their edges
                self._place_next()
            rejected_ids = {id(loop) for loop in rejected}
            self._loops = [loop for loop in self._loops if id(loop) not in rejected_ids]
            self.rejected += rejected
        return rejected

    def T_map_odom(self) -> np.ndarray:
        """Correction from the odometry frame to the map frame at the newest keyframe (identity while the odometry
        is taken as it is and no loop is closed)."""
        with self._lock:
            return self._T_map_odom.copy()

    def poses(self) -> np.ndarray:
        """Corrected T_map_base of every keyframe, (N, 4, 4), indexed by keyframe id."""
        with self._lock:
            return np.array(self._T_map_base).reshape(-1, 4, 4)

    def _components(self, loops: list[LoopEdge]) -> list[int]:
        """Per session, the lowest session it is tied to by loops (0: merged into the map)."""
        label = list(range(len(self._session_starts)))

        def root(s: int) -> int:
            while label[s] != s:
                s = label[s]
            return s

        for loop in loops:
            a, b = sorted((root(self.session_of(loop.source_id)), root(self.session_of(loop.target_id))))
            label[b] = a
        return [root(s) for s in range(len(label))]

    def _join_sessions(self, edge: LoopEdge) -> None:
        """A loop between two sessions not yet tied: move the later one's nodes rigidly so the loop holds."""
        components = self._components(self._loops)
        source, target = (components[self.session_of(i)] for i in (edge.source_id, edge.target_id))
        if source == target:
            return
        moved = max(source, target)
        if moved == source:  # T_map_source should be T_map_target @ T_target_source
            correction = (
                self._T_map_base[edge.target_id] @ edge.T_target_source @ invert(self._T_map_base[edge.source_id])
            )
        else:
            correction = (
                self._T_map_base[edge.source_id]
                @ invert(edge.T_target_source)
                @ invert(self._T_map_base[edge.target_id])
            )
        for key in range(len(self._T_map_base)):
            if components[self.session_of(key)] == moved:
                self._T_map_base[key] = correction @ self._T_map_base[key]
        if components[self.session_of(len(self._T_map_base) - 1)] == moved:
            self._T_map_odom = correction @ self._T_map_odom

    def _factor_graph(self, count: int, loops: list[LoopEdge]):
        """(graph, number of leading known-inlier factors): anchor, gauge priors and odometry first, then the loops."""
        gtsam = self._gtsam
        graph = gtsam.NonlinearFactorGraph()
        if count:
            graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(self._T_odom_base[0]), self._anchor_noise))
        components = self._components(loops)
        for session, start in enumerate(self._session_starts[1:], 1):
            if start < count and components[session] == session:  # not tied to an earlier session: hold it
                graph.add(gtsam.PriorFactorPose3(start, gtsam.Pose3(self._T_map_base[start]), self._anchor_noise))
        for key in range(1, count):
            if self._edges[key] is not None:  # none across sessions: their frames are unrelated
                noise = self._matched_noise if self._matched[key] else self._odometry_noise
                graph.add(gtsam.BetweenFactorPose3(key - 1, key, gtsam.Pose3(self._edges[key]), noise))
        known_inliers = graph.size()
        loop_noise = self._loop_noise if self.config.robust_kernel in ("gnc", "none") else self._m_estimator()
        for loop in loops:
            # Between(target, source) measures inv(T_map_target) @ T_map_source = T_target_source.
            graph.add(
                gtsam.BetweenFactorPose3(loop.target_id, loop.source_id, gtsam.Pose3(loop.T_target_source), loop_noise)
            )
        return graph, known_inliers

    def _solve(self, graph, estimate, known_inliers: int, loop_count: int):
        """(optimised values, weight of each loop edge: 0..1 with GNC, 1 otherwise)."""
        gtsam = self._gtsam
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.config.max_iterations)
        if self.config.robust_kernel != "gnc" or loop_count == 0:
            return gtsam.LevenbergMarquardtOptimizer(graph, estimate, params).optimize(), np.ones(loop_count)
        gnc_params = gtsam.GncLMParams(params)
        gnc_params.setLossType(gtsam.GncLossType.TLS)
        gnc_params.setKnownInliers(list(range(known_inliers)))
        optimizer = gtsam.GncLMOptimizer(graph, estimate, gnc_params)
        optimizer.setInlierCostThresholdsAtProbability(self.config.gnc_inlier_probability)
        result = optimizer.optimize()
        return result, np.asarray(optimizer.getWeights())[known_inliers:]

    def _diagonal(self, sigma_rotation_deg: float, sigma_translation: float):
        sigmas = np.r_[np.full(3, np.radians(sigma_rotation_deg)), np.full(3, sigma_translation)]
        return self._gtsam.noiseModel.Diagonal.Sigmas(sigmas)

    def _m_estimator(self):
        estimators = self._gtsam.noiseModel.mEstimator
        kernel = {"cauchy": estimators.Cauchy, "huber": estimators.Huber}[self.config.robust_kernel]
        return self._gtsam.noiseModel.Robust.Create(kernel.Create(self.config.kernel_width), self._loop_noise)
