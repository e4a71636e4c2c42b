"""Two sessions in one pose graph: a free transform between them until an inter-session loop ties them."""

import numpy as np

from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.mapping.config import PoseGraphConfig
from predator_ros.mapping.pose_graph import PoseGraph

# The truth: session 1's odometry frame sits 40 m away and turned 100 deg in session 0's (the map's).
T_MAP_ODOM1 = from_xyz_rpy(40.0, -12.0, 0.5, 0.01, -0.02, np.radians(100.0))


def _drive(count: int, step: float = 2.0, turn_deg: float = 3.0) -> list[np.ndarray]:
    poses, T = [], np.eye(4)
    for _ in range(count):
        poses.append(T.copy())
        T = T @ from_xyz_rpy(step, 0.0, 0.0, 0.0, 0.0, np.radians(turn_deg))
    return poses


def _two_session_graph():
    map_poses = _drive(20)  # session 0 in the map frame (its odometry is exact here)
    odom1 = [invert(T_MAP_ODOM1) @ T @ from_xyz_rpy(0.5, 3.5, 0.0, 0.0, 0.0, np.pi) for T in map_poses[::-1]]
    graph = PoseGraph(PoseGraphConfig())
    for key, T in enumerate(map_poses):
        graph.add_keyframe(key, T)
    assert graph.start_session() == 1
    for key, T in enumerate(odom1, start=len(map_poses)):
        graph.add_keyframe(key, T)
    return graph, map_poses, odom1


def _loop(graph, map_poses, odom1, source: int, target: int, T_error=None):
    """Loop from session-1 keyframe `source` (its index in session 1) to map keyframe `target`."""
    T_target_source = (
        invert(map_poses[target]) @ T_MAP_ODOM1 @ odom1[source] @ (np.eye(4) if T_error is None else T_error)
    )
    return graph.add_loop(len(map_poses) + source, target, T_target_source)


def test_session_is_free_until_an_inter_session_loop_ties_it_to_the_map():
    graph, map_poses, odom1 = _two_session_graph()
    assert graph.session_starts == [0, 20]
    assert graph.session_T_map_odom(1) is None
    graph.optimize()  # a session without inter-session loops stays where it is drawn (the map origin)
    assert np.allclose(graph.poses()[20], odom1[0], atol=1e-6)
    update = _loop(graph, map_poses, odom1, 5, 14)
    assert update.optimized and not update.rejected
    T = graph.session_T_map_odom(1)
    assert np.linalg.norm(T[:3, 3] - T_MAP_ODOM1[:3, 3]) < 1e-3
    assert np.allclose(T[:3, :3], T_MAP_ODOM1[:3, :3], atol=1e-4)
    assert np.allclose(graph.poses()[20:], [T_MAP_ODOM1 @ T for T in odom1], atol=1e-3)


def test_an_inconsistent_inter_session_loop_is_rejected_by_the_others():
    graph, map_poses, odom1 = _two_session_graph()
    for source, target in ((2, 17), (8, 11), (14, 5)):
        assert not _loop(graph, map_poses, odom1, source, target).rejected
    wrong = _loop(graph, map_poses, odom1, 10, 9, from_xyz_rpy(8.0, 0.0, 0.0, 0.0, 0.0, np.radians(20.0)))
    assert [(edge.source_id, edge.target_id) for edge in wrong.rejected] == [(30, 9)]
    assert np.linalg.norm(graph.session_T_map_odom(1)[:3, 3] - T_MAP_ODOM1[:3, 3]) < 1e-2
