"""Odometry edges measured by ICP (real Open3D): drift fixed where the geometry allows, odometry kept where not."""

import numpy as np
import pytest
from registration_scene import scan, street_scene

from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.mapping.config import PoseGraphConfig
from predator_ros.mapping.odometry_edges import OdometryEdges
from predator_ros.mapping.pipeline import EDGE_BACKLOG
from predator_ros.mapping.pose_graph import PoseGraph

# 3 % scale error and 0.3 deg of heading per 1.5 m step: the bad odometry of the drift sweep, and more.
BIAS = from_xyz_rpy(0.045, 0.0, 0.0, 0.0, 0.0, np.radians(0.3))


def _drive(steps: int = 6, step: float = 1.5):
    truth = [from_xyz_rpy(i * step, 0.3 * np.sin(i / 3), 1.7, 0, 0, np.radians(2.0 * i)) for i in range(steps)]
    odometry = [truth[0]]
    for a, b in zip(truth[:-1], truth[1:]):
        odometry.append(odometry[-1] @ invert(a) @ b @ BIAS)
    return truth, odometry


def _edges(world, truth, odometry, **config):
    edges = OdometryEdges(PoseGraphConfig(**config))
    return [edges.measure(scan(world, T, 30.0, seed=i), T_odom) for i, (T, T_odom) in enumerate(zip(truth, odometry))]


def _errors(T_estimate, T_truth):
    error = invert(T_truth) @ T_estimate
    return np.linalg.norm(error[:3, 3]), rotation_angle_deg(error[:3, :3])


def test_icp_edges_remove_the_odometry_scale_and_heading_error():
    truth, odometry = _drive()
    edges = _edges(street_scene(seed=3), truth, odometry)
    assert edges[0] is None  # the first keyframe of a drive has no edge
    for i, edge in enumerate(edges[1:], 1):
        T_truth = invert(truth[i - 1]) @ truth[i]
        assert edge.source == "icp"
        translation, rotation = _errors(edge.T_previous_current, T_truth)
        odometry_translation, odometry_rotation = _errors(invert(odometry[i - 1]) @ odometry[i], T_truth)
        assert translation < 0.5 * odometry_translation and rotation < 0.25 * odometry_rotation


def _corridor(length: float = 120.0, width: float = 8.0, height: float = 5.0, spacing: float = 0.3) -> np.ndarray:
    """Flat ground between two flat walls: nothing constrains motion along the corridor."""
    rng = np.random.default_rng(0)
    count = int(length * width / spacing**2)
    ground = np.column_stack([rng.uniform(-length / 2, length / 2, count), rng.uniform(-width / 2, width / 2, count)])
    parts = [np.column_stack([ground, np.zeros(count)])]
    count = int(length * height / spacing**2)
    for side in (-width / 2, width / 2):
        x, z = rng.uniform(-length / 2, length / 2, count), rng.uniform(0.0, height, count)
        parts.append(np.column_stack([x, np.full(count, side), z]))
    return np.concatenate(parts)


def test_a_corridor_keeps_the_odometry_edge():
    truth = [from_xyz_rpy(1.5 * i, 0.0, 1.7, 0, 0, 0) for i in range(3)]
    edges = _edges(_corridor(), truth, truth)
    assert [edge.source for edge in edges[1:]] == ["odometry_degenerate"] * 2
    assert np.allclose(edges[1].T_previous_current, invert(truth[0]) @ truth[1])


def test_icp_far_from_odometry_is_not_trusted():
    truth, odometry = _drive(steps=2)
    edges = _edges(street_scene(seed=3), truth, odometry, edge_max_deviation_translation=0.01)
    assert edges[1].source == "odometry_far_from_icp"
    assert np.allclose(edges[1].T_previous_current, invert(odometry[0]) @ odometry[1])


def test_pose_graph_places_keyframes_by_their_measured_edges():
    truth, odometry = _drive()
    graph = PoseGraph(PoseGraphConfig())
    for i, T_odom in enumerate(odometry):
        graph.add_keyframe(i, T_odom, None if i == 0 else invert(truth[i - 1]) @ truth[i])
    # Measured edges are the truth here: the map follows the truth, and map -> odom maps odometry onto it.
    assert np.allclose(graph.poses(), np.array(truth), atol=1e-9)
    assert np.allclose(graph.T_map_odom() @ odometry[-1], truth[-1], atol=1e-9)
    assert graph.edge(0) is None and np.allclose(graph.edge(3), invert(truth[2]) @ truth[3])
    # What odometry predicts between two keyframes, for the acceptance: the measured edges chained, not the odometry.
    assert np.allclose(graph.dead_reckoned(5, 1), invert(truth[1]) @ truth[5], atol=1e-9)
    # An optimisation (here with a loop edge that agrees) keeps them, and later keyframes chain on.
    graph.add_loop(5, 0, invert(truth[0]) @ truth[5])
    assert np.allclose(graph.poses(), np.array(truth), atol=1e-4)
    extra = truth[-1] @ from_xyz_rpy(1.5, 0, 0, 0, 0, 0)
    graph.add_keyframe(6, odometry[-1] @ from_xyz_rpy(2.0, 0, 0, 0, 0, 0), from_xyz_rpy(1.5, 0, 0, 0, 0, 0))
    assert np.allclose(graph.poses()[6], extra, atol=1e-4)


def test_a_later_measured_edge_moves_the_rest_of_its_session_with_it():
    truth, odometry = _drive()
    graph = PoseGraph(PoseGraphConfig())
    for i, T_odom in enumerate(odometry):
        graph.add_keyframe(i, T_odom)  # the odometry motion, as the scan thread adds them
    graph.start_session()
    graph.add_keyframe(6, from_xyz_rpy(0, 50, 0, 0, 0, 0))
    graph.add_keyframe(7, from_xyz_rpy(2, 50, 0, 0, 0, 0))
    second_session = graph.poses()[6:].copy()
    for i in range(1, 6):  # measured later, in order, as the worker does
        graph.replace_edge(i, invert(truth[i - 1]) @ truth[i])
    assert np.allclose(graph.poses()[:6], np.array(truth), atol=1e-9)
    assert np.allclose(graph.dead_reckoned(5, 1), invert(truth[1]) @ truth[5], atol=1e-9)
    assert np.allclose(graph.poses()[6:], second_session)  # another session's frame is not touched
    with pytest.raises(ValueError, match="starts a session"):
        graph.replace_edge(6, np.eye(4))


def _street_pipeline():
    config = with_updates(MappingConfig(), {"keyframe.distance": 1.0, "keyframe.voxel_size": 0.4})
    return LoopClosurePipeline(config, verifier=lambda source, target, init: None)


def test_the_scan_thread_leaves_the_edge_icp_to_the_worker():
    truth, odometry = _drive()
    world = street_scene(seed=3)
    pipeline = _street_pipeline()
    for i, (T, T_odom) in enumerate(zip(truth, odometry)):
        pipeline.process_scan(0.2 * i, scan(world, T, 30.0, seed=i), T_odom)
    assert "edges_icp" not in pipeline.stats.counts  # the scan thread only queued them
    assert np.allclose(pipeline.odometry_between(5, 0), invert(odometry[0]) @ odometry[5])
    assert pipeline.verify_pending() == []  # no candidate, but the edges are measured first
    assert pipeline.stats.counts["edges_icp"] == 5
    translation, rotation = _errors(pipeline.odometry_between(5, 0), invert(truth[0]) @ truth[5])
    odometry_translation, _ = _errors(invert(odometry[0]) @ odometry[5], invert(truth[0]) @ truth[5])
    assert translation < 0.5 * odometry_translation and rotation < 0.5
    assert np.allclose(pipeline.positions(full=True)[5], truth[5] @ invert(truth[0]) @ odometry[0], atol=0.1)


def test_without_a_worker_the_scan_thread_measures_beyond_the_backlog():
    world = street_scene(seed=3)
    pipeline = _street_pipeline()
    steps = EDGE_BACKLOG + 4
    for i in range(steps):
        T = from_xyz_rpy(1.5 * (i % 12), 0, 1.7, 0, 0, 0)  # back and forth: the scene stays in range
        pipeline.process_scan(0.2 * i, scan(world, T, 30.0, seed=i), T)
    counts = pipeline.stats.counts
    assert counts["keyframes"] == steps
    assert sum(v for k, v in counts.items() if k.startswith("edges_")) == steps - 1 - EDGE_BACKLOG
