"""Pose graph over keyframes: odometry edges between consecutive keyframes, robust loop edges.

Nodes are T_map_base of each keyframe; the first is anchored at its odometry pose, so map and
odom coincide until a loop is closed. Loop edges are the only suspects: by default the graph is
solved with graduated non-convexity (GTSAM's GNC with a truncated-least-squares loss, odometry and
anchor as known inliers). GNC starts from the least-squares solution, where a single correct loop
after a long drift is fully taken in (the odometry chain is far more flexible than one loop edge),
and then turns non-convex step by step; an edge that stays inconsistent with odometry and the
other loops ends with weight 0 and is rejected for good, so callers can report it. The classical
M-estimators (Cauchy, Huber) remain as choices: they only bound a wrong edge's pull and never say
which edge was wrong.

Optimisation runs on a snapshot taken under the lock, so keyframes keep arriving meanwhile; those
added in the meantime are re-anchored afterwards via the new map -> odom correction.
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert
from predator_ros.mapping.config import PoseGraphConfig

GNC_INLIER_WEIGHT = 0.5  # GNC's TLS weights end at 0 or 1; anything in between is undecided


def _import_gtsam():
    try:
        import gtsam
    except ImportError as error:
        raise ImportError("pose_graph.enabled needs GTSAM: pip install 'gtsam>=4.3' "
                          "(or set pose_graph.enabled: false)") from error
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
        self._T_map_base: list[np.ndarray] = []  # current estimate, the optimiser's initial values
        self._T_map_odom = np.eye(4)
        self._loops: list[LoopEdge] = []  # active loop edges; rejected ones are removed
        self.rejected: list[LoopEdge] = []
        # gtsam's Pose3 tangent is ordered (rotation, translation).
        self._odometry_noise = self._diagonal(config.odometry_sigma_rotation_deg, config.odometry_sigma_translation)
        self._loop_noise = self._diagonal(config.loop_sigma_rotation_deg, config.loop_sigma_translation)
        self._anchor_noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)

    def __len__(self) -> int:
        return len(self._T_odom_base)

    @property
    def loop_count(self) -> int:
        return len(self._loops)

    def add_keyframe(self, keyframe_id: int, T_odom_base: np.ndarray) -> None:
        """Add the next keyframe (ids must come in order 0, 1, 2, ...) with its odometry edge."""
        with self._lock:
            if keyframe_id != len(self._T_odom_base):
                raise ValueError(f"pose graph expects keyframe {len(self._T_odom_base)}, got {keyframe_id}")
            self._T_odom_base.append(np.array(T_odom_base, dtype=float))
            self._T_map_base.append(self._T_map_odom @ T_odom_base)

    def add_loop(self, source_id: int, target_id: int, T_target_source: np.ndarray, *,
                 optimize: bool = True) -> GraphUpdate:
        """Add a loop edge; optimise when `optimize_every` loops have gathered."""
        with self._lock:
            if not (0 <= min(source_id, target_id) and max(source_id, target_id) < len(self._T_odom_base)):
                raise ValueError(f"loop {source_id}->{target_id} refers to a keyframe not in the graph")
            self._loops.append(LoopEdge(source_id, target_id, np.array(T_target_source, dtype=float)))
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
            self._T_map_base = [result.atPose3(key).matrix() if key < count else self._T_map_odom @ T_odom_base
                                for key, T_odom_base in enumerate(self._T_odom_base)]
            rejected_ids = {id(loop) for loop in rejected}
            self._loops = [loop for loop in self._loops if id(loop) not in rejected_ids]
            self.rejected += rejected
        return rejected

    def T_map_odom(self) -> np.ndarray:
        """Correction from the odometry frame to the map frame (identity until a loop is closed)."""
        with self._lock:
            return self._T_map_odom.copy()

    def poses(self) -> np.ndarray:
        """Corrected T_map_base of every keyframe, (N, 4, 4), indexed by keyframe id."""
        with self._lock:
            return np.array(self._T_map_base).reshape(-1, 4, 4)

    def _factor_graph(self, count: int, loops: list[LoopEdge]):
        """(graph, number of leading known-inlier factors): anchor and odometry first, then the loops."""
        gtsam = self._gtsam
        graph = gtsam.NonlinearFactorGraph()
        if count:
            graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(self._T_odom_base[0]), self._anchor_noise))
        for key in range(1, count):
            T_previous_current = invert(self._T_odom_base[key - 1]) @ self._T_odom_base[key]
            graph.add(gtsam.BetweenFactorPose3(key - 1, key, gtsam.Pose3(T_previous_current), self._odometry_noise))
        known_inliers = graph.size()
        loop_noise = self._loop_noise if self.config.robust_kernel in ("gnc", "none") else self._m_estimator()
        for loop in loops:
            # Between(target, source) measures inv(T_map_target) @ T_map_source = T_target_source.
            graph.add(gtsam.BetweenFactorPose3(loop.target_id, loop.source_id, gtsam.Pose3(loop.T_target_source),
                                               loop_noise))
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
