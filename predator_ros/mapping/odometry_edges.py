"""Odometry edges of the pose graph, measured by the LiDAR: ICP of each keyframe against the ones before it.

Loop closures fix what they can observe: the heading and position at a revisit. They cannot observe a
scale error of the odometry (a uniformly stretched drive closes its loops just as well), and they leave the
drift of stretches driven once. So, when `pose_graph.odometry_edges` is 'icp' ('auto' with an odometry topic; KISS-ICP's
own odometry is already scan-to-map ICP, and re-measuring it cost more than it gained), the edge between two
consecutive keyframes is re-measured by point-to-plane ICP of the new keyframe's cloud against the last
few keyframes' clouds, started at the odometry motion; the odometry edge is kept where ICP cannot be trusted:
  - too few of the new cloud's points found a partner (fitness), e.g. a scan of mostly sky;
  - the geometry leaves a direction unconstrained (a straight tunnel or an open field), measured by the
    weakest eigenvalue of the mean n n^T of the matched target normals;
  - ICP moved further from odometry than any odometry worth having errs between two keyframes.

EdgeBacklog keeps the keyframes whose edge is still the odometry motion: the scan thread adds each new
keyframe, and whoever calls `measure` (the worker before each verification, the scan thread only when the
backlog grows long) measures them one at a time, in keyframe order.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import open3d as o3d

from predator_ros.geometry.transforms import invert, rotation_angle_deg
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.config import PoseGraphConfig
from predator_ros.mapping.stats import MappingStats

_registration = o3d.pipelines.registration
NORMAL_RADIUS_VOXELS = 2.5  # normals from neighbourhoods of 2.5 voxels, as the registration's preprocessing
NORMAL_MAX_NN = 30


class Edge(NamedTuple):
    """T_previous_current: the measured motion between two consecutive keyframes, and where it came from."""

    T_previous_current: np.ndarray
    source: str  # "icp", or "odometry_<why ICP was not used>"


class _Recent(NamedTuple):
    points: np.ndarray  # (N, 3) in its base frame
    normals: np.ndarray  # (N, 3)
    T_odom_base: np.ndarray
    T_local_base: np.ndarray  # its pose along the chain of measured edges (any fixed frame)


class OdometryEdges:
    """Measures each keyframe's edge to the previous keyframe by ICP against the last few keyframes (a local map
    in the previous keyframe's frame: more structure, less drift than one cloud); `measure` once per keyframe."""

    def __init__(self, config: PoseGraphConfig):
        self.config = config
        self._recent: deque[_Recent] = deque(maxlen=config.edge_local_map_keyframes)

    def reset(self) -> None:
        """The next keyframe starts a drive in another odometry frame: it has no edge to the last one."""
        self._recent.clear()

    def measure(self, points: np.ndarray, T_odom_base: np.ndarray) -> Edge | None:
        """The edge from the previous keyframe to this one (None for the first keyframe of a drive); `points`:
        the keyframe's cloud (N, 3) in its base frame."""
        voxel_size = self.config.edge_icp_voxel_size
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(voxel_downsample(points, voxel_size)))
        cloud.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(radius=NORMAL_RADIUS_VOXELS * voxel_size, max_nn=NORMAL_MAX_NN)
        )
        T_odom_base = np.asarray(T_odom_base, dtype=float)
        edge = None
        if self._recent:
            previous = self._recent[-1]
            edge = self._icp(cloud, self._local_map(), invert(previous.T_odom_base) @ T_odom_base)
        T_local_base = np.eye(4) if edge is None else self._recent[-1].T_local_base @ edge.T_previous_current
        self._recent.append(_Recent(np.asarray(cloud.points), np.asarray(cloud.normals), T_odom_base, T_local_base))
        return edge

    def _local_map(self) -> o3d.geometry.PointCloud:
        """The recent keyframes' clouds with their normals, in the previous keyframe's frame."""
        T_previous_local = invert(self._recent[-1].T_local_base)
        points, normals = [], []
        for recent in self._recent:
            T = T_previous_local @ recent.T_local_base
            points.append(recent.points @ T[:3, :3].T + T[:3, 3])
            normals.append(recent.normals @ T[:3, :3].T)
        local = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(points)))
        local.normals = o3d.utility.Vector3dVector(np.concatenate(normals))
        return local

    def _icp(self, cloud, local_map, T_odometry: np.ndarray) -> Edge:
        c = self.config
        result = _registration.registration_icp(
            cloud,
            local_map,
            c.edge_icp_distance,
            T_odometry,
            _registration.TransformationEstimationPointToPlane(),
            _registration.ICPConvergenceCriteria(max_iteration=c.edge_icp_iterations),
        )
        T = np.array(result.transformation)
        if result.fitness < c.edge_min_fitness:
            return Edge(T_odometry, "odometry_low_fitness")
        matched = np.asarray(result.correspondence_set)[:, 1]
        normals = np.asarray(local_map.normals)[matched]
        if np.linalg.eigvalsh(normals.T @ normals / len(normals))[0] < c.edge_min_constraint:
            return Edge(T_odometry, "odometry_degenerate")
        deviation = invert(T_odometry) @ T
        if (
            np.linalg.norm(deviation[:3, 3]) > c.edge_max_deviation_translation
            or rotation_angle_deg(deviation[:3, :3]) > c.edge_max_deviation_rotation_deg
        ):
            return Edge(T_odometry, "odometry_far_from_icp")
        return Edge(T, "icp")


class _PendingEdge(NamedTuple):
    keyframe_id: int
    cloud: np.ndarray
    T_odom_base: np.ndarray
    first_of_session: bool


class EdgeBacklog:
    """Keyframes waiting for their edge to be measured; `on_measured(keyframe_id, T_previous_current)` is
    called for each edge ICP measured (the caller replaces the pose graph's edge with it)."""

    def __init__(self, config: PoseGraphConfig, stats: MappingStats, on_measured: Callable[[int, np.ndarray], None]):
        self.edges = OdometryEdges(config)
        self.stats, self.on_measured = stats, on_measured
        self._pending: deque[_PendingEdge] = deque()
        self._pending_lock = threading.Lock()  # the scan thread adds while the worker takes
        self._measuring = threading.Lock()  # edges are measured one at a time, in keyframe order

    def __len__(self) -> int:
        return len(self._pending)

    def add(self, keyframe_id: int, cloud: np.ndarray, T_odom_base: np.ndarray, first_of_session: bool) -> None:
        with self._pending_lock:
            self._pending.append(_PendingEdge(keyframe_id, cloud, T_odom_base, first_of_session))

    def measure(self, max_pending: int = 0) -> None:
        """Measure the oldest waiting edges until at most `max_pending` wait."""
        if len(self._pending) <= max_pending:  # the scan thread must not wait for the worker's edges
            return
        with self._measuring:
            while True:
                with self._pending_lock:
                    if len(self._pending) <= max_pending:
                        return
                    pending = self._pending.popleft()
                if pending.first_of_session:
                    self.edges.reset()
                with self.stats.time("odometry_edge"):
                    edge = self.edges.measure(pending.cloud, pending.T_odom_base)
                if edge is None:
                    continue
                self.stats.add("counts", f"edges_{edge.source}")
                if edge.source == "icp":
                    self.on_measured(pending.keyframe_id, edge.T_previous_current)
