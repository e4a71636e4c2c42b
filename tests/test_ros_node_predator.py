"""The registrar's PREDATOR path with an untrained network (seeded): the checkpoint loads from
`verification.weights`, each keyframe is encoded once and cached, verified pairs carry predicted
overlap and matchability in the loop closure and the overlap cloud. Accuracy needs trained weights
(tests/test_ros_node_loops.py runs the end-to-end loop with the shipped ones)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from registration_scene import scan, scan_pair, street_scene
from ros_node_harness import running_registrar, wait_for

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.messages.decode import pointcloud2_to_array
from predator_ros.messages.display import OVERLAP_FIELDS
from predator_ros.model import ModelConfig, PredatorModel, save_checkpoint
from predator_ros.ros.conversions import array_to_pointcloud2
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("weights") / "untrained.pt"
    save_checkpoint(path, PredatorModel(ModelConfig.cpu_lean()))
    return path


def test_predator_verifies_stored_pairs_with_cached_encodings(ros_context, weights):
    world = street_scene(seed=2)
    parameters = {"verification.weights": str(weights), "odometry_topic": "odom", "reliability": "reliable"}
    with running_registrar(ros_context, parameters) as harness:
        for i in range(3):
            T = from_xyz_rpy(2.0 * i, 0.0, 1.7, 0.0, 0.0, 0.0)
            harness.send_scan(scan(world, T, 15.0, seed=i), 10.0 + i, T_odom_base=T)
        assert wait_for(lambda: harness.node.pipeline.keyframes.next_id == 3), harness.node.summary()
        for source, target in ((2, 0), (2, 1)):
            response = harness.call(
                harness.register_keyframes, RegisterKeyframes.Request(source_id=source, target_id=target)
            )
            assert response.success, response.message
            loop = response.loop_closure
            assert 0 <= loop.source_overlap <= 1 and 0 <= loop.target_overlap <= 1
        # Keyframe 2 took part twice but was encoded once.
        assert harness.node.pipeline.stats.timings()["encode"]["count"] == 3
        assert all(harness.node.pipeline.keyframes.lookup(i).keyframe.encoding is not None for i in range(3))
        assert wait_for(lambda: len(harness.received["overlap_cloud"]) == 2)
        values = pointcloud2_to_array(harness.received["overlap_cloud"][0], OVERLAP_FIELDS, drop_nonfinite=False)
        scores = values[:, 3:5]
        assert np.isfinite(scores).all() and scores.min() >= 0 and scores.max() <= 1 and scores.std() > 0

        source, target, _ = scan_pair(seed=4, max_range=15.0)
        response = harness.call(
            harness.register_clouds,
            RegisterClouds.Request(source=array_to_pointcloud2(source), target=array_to_pointcloud2(target)),
        )
        assert response.success and response.message.startswith("predator/prob_om: "), response.message
        assert 0 <= response.source_overlap <= 1 and response.inlier_count > 0
