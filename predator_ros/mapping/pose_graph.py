"""Pose graph over keyframes: odometry edges between consecutive keyframes, robust loop edges.

Nodes are T_map_base of each keyframe; the first is anchored at its odometry pose, so map and
odom coincide until a loop is closed. Loop edges carry a robust kernel (Cauchy by default): a
wrong loop that slipped past acceptance then pulls with a bounded force instead of bending the
whole trajectory. Optimisation is batch Levenberg-Marquardt on a snapshot taken under the lock,
so keyframes keep arriving while it runs; those added meanwhile are re-anchored afterwards via
the new map -> odom correction.
"""

from __future__ import annotations

import threading

import numpy as np

from predator_ros.geometry.transforms import invert
from predator_ros.mapping.config import PoseGraphConfig


def _import_gtsam():
    try:
        import gtsam
    except ImportError as error:
        raise ImportError("pose_graph.enabled needs GTSAM: pip install 'gtsam>=4.3' "
                          "(or set pose_graph.enabled: false)") from error
    return gtsam


class PoseGraph:
    def __init__(self, config: PoseGraphConfig):
        self.config = config
        self._gtsam = gtsam = _import_gtsam()
        self._lock = threading.Lock()
        self._graph = gtsam.NonlinearFactorGraph()
        self._T_odom_base: list[np.ndarray] = []
        self._T_map_base: list[np.ndarray] = []  # current estimate, the optimiser's initial values
        self._T_map_odom = np.eye(4)
        self.loop_count = 0
        # gtsam's Pose3 tangent is ordered (rotation, translation).
        self._odometry_noise = self._diagonal(config.odometry_sigma_rotation_deg, config.odometry_sigma_translation)
        self._loop_noise = self._robust(self._diagonal(config.loop_sigma_rotation_deg, config.loop_sigma_translation))

    def __len__(self) -> int:
        return len(self._T_odom_base)

    def add_keyframe(self, keyframe_id: int, T_odom_base: np.ndarray) -> None:
        """Add the next keyframe (ids must come in order 0, 1, 2, ...) with its odometry edge."""
        gtsam = self._gtsam
        with self._lock:
            if keyframe_id != len(self._T_odom_base):
                raise ValueError(f"pose graph expects keyframe {len(self._T_odom_base)}, got {keyframe_id}")
            if keyframe_id == 0:
                anchor = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
                self._graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(T_odom_base), anchor))
            else:
                T_previous_current = invert(self._T_odom_base[-1]) @ T_odom_base
                self._graph.add(gtsam.BetweenFactorPose3(keyframe_id - 1, keyframe_id,
                                                         gtsam.Pose3(T_previous_current), self._odometry_noise))
            self._T_odom_base.append(np.array(T_odom_base, dtype=float))
            self._T_map_base.append(self._T_map_odom @ T_odom_base)

    def add_loop(self, source_id: int, target_id: int, T_target_source: np.ndarray, *, optimize: bool = True) -> bool:
        """Add a loop edge; optimise when `optimize_every` loops have gathered. True if it optimised."""
        with self._lock:
            if not (0 <= min(source_id, target_id) and max(source_id, target_id) < len(self._T_odom_base)):
                raise ValueError(f"loop {source_id}->{target_id} refers to a keyframe not in the graph")
            # Between(target, source) measures inv(T_map_target) @ T_map_source = T_target_source.
            self._graph.add(self._gtsam.BetweenFactorPose3(target_id, source_id, self._gtsam.Pose3(T_target_source),
                                                           self._loop_noise))
            self.loop_count += 1
            due = optimize and self.loop_count % self.config.optimize_every == 0
        if due:
            self.optimize()
        return due

    def optimize(self) -> None:
        gtsam = self._gtsam
        with self._lock:
            graph, count = self._graph.clone(), len(self._T_odom_base)
            estimate = gtsam.Values()
            for key, T_map_base in enumerate(self._T_map_base):
                estimate.insert(key, gtsam.Pose3(T_map_base))
        if count == 0:
            return
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.config.max_iterations)
        result = gtsam.LevenbergMarquardtOptimizer(graph, estimate, params).optimize()
        with self._lock:
            latest = result.atPose3(count - 1).matrix()
            self._T_map_odom = latest @ invert(self._T_odom_base[count - 1])
            self._T_map_base = [result.atPose3(key).matrix() if key < count else self._T_map_odom @ T_odom_base
                                for key, T_odom_base in enumerate(self._T_odom_base)]

    def T_map_odom(self) -> np.ndarray:
        """Correction from the odometry frame to the map frame (identity until a loop is closed)."""
        with self._lock:
            return self._T_map_odom.copy()

    def poses(self) -> np.ndarray:
        """Corrected T_map_base of every keyframe, (N, 4, 4), indexed by keyframe id."""
        with self._lock:
            return np.array(self._T_map_base).reshape(-1, 4, 4)

    def _diagonal(self, sigma_rotation_deg: float, sigma_translation: float):
        sigmas = np.r_[np.full(3, np.radians(sigma_rotation_deg)), np.full(3, sigma_translation)]
        return self._gtsam.noiseModel.Diagonal.Sigmas(sigmas)

    def _robust(self, noise):
        estimators = self._gtsam.noiseModel.mEstimator
        kernel = {"cauchy": estimators.Cauchy, "huber": estimators.Huber}.get(self.config.robust_kernel)
        return noise if kernel is None else \
            self._gtsam.noiseModel.Robust.Create(kernel.Create(self.config.kernel_width), noise)
