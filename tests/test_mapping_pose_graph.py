"""Pose graph (real GTSAM): a loop edge removes drift; GNC rejects a wrong edge, M-estimators bound its pull."""

import numpy as np

from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.mapping.config import PoseGraphConfig
from predator_ros.mapping.pose_graph import PoseGraph


def _square(side: float = 20.0, step: float = 2.0) -> list[np.ndarray]:
    """Ground-truth keyframe poses around a square, ending where it started (41 poses)."""
    corners = [(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)]
    poses = []
    for edge, (x0, y0) in enumerate(corners):
        yaw = edge * np.pi / 2
        for i in range(int(side / step)):
            poses.append(from_xyz_rpy(x0 + i * step * np.cos(yaw), y0 + i * step * np.sin(yaw), 0, 0, 0, yaw))
    return poses + [poses[0].copy()]


def _drifted(truth: list[np.ndarray]) -> list[np.ndarray]:
    """Odometry with a heading bias of 0.2 deg and 1 % scale error per step (about 2 m off at the end)."""
    bias = from_xyz_rpy(0.02, 0.0, 0.0, 0.0, 0.0, np.radians(0.2))
    odometry = [truth[0]]
    for a, b in zip(truth[:-1], truth[1:]):
        odometry.append(odometry[-1] @ invert(a) @ b @ bias)
    return odometry


def _graph(odometry, loops, **config) -> np.ndarray:
    graph = PoseGraph(PoseGraphConfig(**config))
    for i, T in enumerate(odometry):
        graph.add_keyframe(i, T)
    for source, target, T in loops:
        graph.add_loop(source, target, T)
    return graph


def _ate(poses, truth) -> float:
    return float(np.sqrt(np.mean([np.sum((p[:3, 3] - t[:3, 3]) ** 2) for p, t in zip(poses, truth)])))


TRUTH = _square()
ODOMETRY = _drifted(TRUTH)
LAST = len(TRUTH) - 1
TRUE_LOOP = (LAST, 0, invert(TRUTH[0]) @ TRUTH[LAST])
WRONG_LOOP = (20, 0, from_xyz_rpy(1.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # claims the far corner is next to the start


def test_loop_edge_removes_end_point_drift_and_sets_map_to_odom():
    odometry_error = np.linalg.norm(ODOMETRY[LAST][:3, 3] - TRUTH[LAST][:3, 3])
    assert odometry_error > 1.5
    graph = _graph(ODOMETRY, [TRUE_LOOP])
    poses = graph.poses()
    assert np.linalg.norm(poses[LAST][:3, 3] - TRUTH[LAST][:3, 3]) < 0.1 * odometry_error
    assert _ate(poses, TRUTH) < 0.5 * _ate(ODOMETRY, TRUTH)
    # map -> odom maps the latest odometry pose onto its corrected pose.
    assert np.allclose(graph.T_map_odom() @ ODOMETRY[LAST], poses[LAST], atol=1e-9)
    assert np.allclose(poses[0], ODOMETRY[0], atol=1e-6)  # anchored


def test_before_any_loop_map_equals_odom():
    graph = _graph(ODOMETRY, [])
    assert np.allclose(graph.T_map_odom(), np.eye(4))
    assert np.allclose(graph.poses(), np.array(ODOMETRY))


def test_m_estimator_down_weights_a_wrong_loop_edge():
    robust = _graph(ODOMETRY, [TRUE_LOOP, WRONG_LOOP], robust_kernel="cauchy").poses()
    plain = _graph(ODOMETRY, [TRUE_LOOP, WRONG_LOOP], robust_kernel="none").poses()
    assert _ate(robust, TRUTH) < 0.5  # about what the true loop alone gives
    assert _ate(plain, TRUTH) > 5.0  # a Gaussian edge drags the far corner over


def _loops_along(truth, sources, targets):
    return [(s, t, invert(truth[t]) @ truth[s]) for s, t in zip(sources, targets)]


def test_gnc_rejects_an_injected_inconsistent_loop_and_reports_it():
    true_loops = _loops_along(TRUTH, [LAST, LAST - 1, LAST - 2], [0, 39, 38])
    graph = _graph(ODOMETRY, true_loops)
    assert graph.rejected == []
    update = graph.add_loop(*WRONG_LOOP)
    assert update.optimized and [(e.source_id, e.target_id) for e in update.rejected] == [WRONG_LOOP[:2]]
    assert graph.loop_count == 3 and len(graph.rejected) == 1
    assert _ate(graph.poses(), TRUTH) < 0.5


def test_gnc_takes_a_lone_loop_after_a_large_drift():
    # 3 % scale and 0.5 deg per 2 m step of heading bias: the end is metres and tens of degrees off.
    bias = from_xyz_rpy(0.06, 0.0, 0.0, 0.0, 0.0, np.radians(0.5))
    odometry = [TRUTH[0]]
    for a, b in zip(TRUTH[:-1], TRUTH[1:]):
        odometry.append(odometry[-1] @ invert(a) @ b @ bias)
    assert np.linalg.norm(odometry[LAST][:3, 3] - TRUTH[LAST][:3, 3]) > 4.0
    graph = _graph(odometry, [TRUE_LOOP])
    assert graph.rejected == [] and np.linalg.norm(graph.poses()[LAST][:3, 3] - TRUTH[LAST][:3, 3]) < 0.5


def test_keyframes_added_after_optimisation_follow_the_correction():
    graph = _graph(ODOMETRY, [TRUE_LOOP])
    extra = ODOMETRY[LAST] @ from_xyz_rpy(2.0, 0, 0, 0, 0, 0)
    graph.add_keyframe(LAST + 1, extra)
    assert np.allclose(graph.poses()[LAST + 1], graph.T_map_odom() @ extra)


def test_edges_replaced_one_by_one_behind_a_long_tail_keep_every_pose_rigid():
    """A worker far behind the scans (a 64-beam drive at 72 km/h) replaces the edges of 80 keyframes while all
    80 are in the graph: each replacement moves the whole tail. Round-off must not compound (it once grew 2x
    per edge, to poses of 1e74 m and a crashed node)."""
    rng = np.random.default_rng(0)
    graph, step, T = PoseGraph(PoseGraphConfig()), from_xyz_rpy(2.0, 0.1, 0.0, 0.001, 0.002, 0.05), np.eye(4)
    for k in range(80):
        graph.add_keyframe(k, T)
        T = T @ step
    chained = np.eye(4)
    for k in range(1, 80):
        edge = step @ from_xyz_rpy(*rng.normal(0.0, 0.01, 6))
        chained = chained @ edge
        edge[:3, :3] *= 1.0 + 1e-13  # a measured edge is a rotation up to round-off
        graph.replace_edge(k, edge)
        # The nodes not yet re-measured are published and searched meanwhile: they must stay rigid too.
        rotations = graph.poses()[:, :3, :3]
        np.testing.assert_allclose(
            rotations.transpose(0, 2, 1) @ rotations, np.broadcast_to(np.eye(3), rotations.shape), atol=1e-9
        )
    np.testing.assert_allclose(graph.poses()[-1], chained, atol=1e-9)


def test_scan_matched_edges_hold_their_heading_where_a_topics_edges_turn():
    """A loop that claims 1 deg more heading than its ten edges: an odometry topic's edges (0.5 deg each) take
    0.38 deg of it, scan-matched ones (KISS-ICP, edge ICP: 0.05 deg) hold the heading and leave it to the loop.
    A re-measured edge (replace_edge) counts as scan-matched."""
    edges = [from_xyz_rpy(0.2, 0.0, 0.0, 0.0, 0.0, 0.0)] * 10
    poses = [np.eye(4)]
    for edge in edges:
        poses.append(poses[-1] @ edge)
    loop = (10, 0, poses[10] @ from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, np.radians(1.0)))

    def heading_taken_by_edges(matched: bool, replaced: bool = False) -> float:
        graph = PoseGraph(PoseGraphConfig())
        for i, T in enumerate(poses):
            graph.add_keyframe(i, T, matched=matched)
        if replaced:
            for i in range(1, len(poses)):
                graph.replace_edge(i, edges[i - 1])
        assert [graph.edge_matched(i) for i in range(1, len(poses))] == [matched or replaced] * 10
        graph.add_loop(*loop)
        end = graph.poses()[10]
        return float(np.degrees(np.arctan2(end[1, 0], end[0, 0])))

    assert heading_taken_by_edges(matched=False) > 0.3
    assert heading_taken_by_edges(matched=True) < 0.02
    assert heading_taken_by_edges(matched=False, replaced=True) < 0.02
