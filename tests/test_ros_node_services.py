"""The registrar's services over loopback DDS, happy and error paths: register_keyframes (stored pairs,
full acceptance), register_clouds (any two clouds), save_keyframes and loading the saved state."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from registration_scene import scan, scan_pair, street_scene
from ros_node_harness import running_registrar, wait_for
from std_srvs.srv import Trigger

from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg
from predator_ros.messages.decode import transform_to_matrix
from predator_ros.ros.conversions import array_to_pointcloud2, matrix_to_transform
from predator_ros.ros.registrar_node import RegistrarNode
from predator_ros_interfaces.srv import RegisterClouds, RegisterKeyframes

STEP = 2.0  # m between the scans of the straight drive
PARAMETERS = {
    "verification.method": "fpfh_ransac",
    "odometry_topic": "odom",
    "reliability": "reliable",
    # Keep clouds of the newest 4 keyframes only, so evicted ones can be asked for.
    "keyframe.max_clouds": 4,
    "keyframe.max_encodings": 2,
}


def truth(i: int) -> np.ndarray:
    return from_xyz_rpy(STEP * i, 0.0, 1.7, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def world():
    return street_scene(seed=3)


@pytest.fixture
def registrar(ros_context, world, tmp_path):
    """A registrar holding 8 keyframes of a straight drive (clouds of keyframes 4-7 only)."""
    with running_registrar(ros_context, {**PARAMETERS, "save_directory": str(tmp_path / "saved")}) as harness:
        for i in range(8):
            harness.send_scan(scan(world, truth(i), 30.0, seed=i), 10.0 + i, T_odom_base=invert(truth(0)) @ truth(i))
        assert wait_for(lambda: harness.node.pipeline.keyframes.next_id == 8), harness.node.summary()
        yield harness


def keyframes_request(source_id: int, target_id: int, guess: np.ndarray | None = None) -> RegisterKeyframes.Request:
    request = RegisterKeyframes.Request(source_id=source_id, target_id=target_id)
    if guess is not None:
        request.use_initial_guess, request.initial_guess = True, matrix_to_transform(guess)
    return request


def test_register_keyframes_verifies_a_stored_pair_and_publishes_it(registrar):
    response = registrar.call(registrar.register_keyframes, keyframes_request(7, 5))
    assert response.success and response.message.startswith("accepted: "), response.message
    loop = response.loop_closure
    assert (loop.source_id, loop.target_id, loop.accepted, loop.reason) == (7, 5, True, "")
    error = invert(from_xyz_rpy(2 * STEP, 0, 0, 0, 0, 0)) @ transform_to_matrix(loop.t_target_source)
    assert np.linalg.norm(error[:3, 3]) < 0.2 and rotation_angle_deg(error[:3, :3]) < 1.0
    assert wait_for(lambda: registrar.received["loop_closures"])
    assert registrar.received["loop_closures"][0].source_id == 7
    assert registrar.node.pipeline.loops[-1].external  # an accepted requested loop enters the pose graph


def test_register_keyframes_errors_are_answers(registrar):
    for request, message in [
        (keyframes_request(5, 5), "source and target are the same keyframe 5"),
        (keyframes_request(6, 999), "unknown keyframe id 999 (known: 0..7)"),
        (keyframes_request(7, 1), "the cloud of keyframe 1 was evicted (keyframe.max_clouds=4)"),
    ]:
        response = registrar.call(registrar.register_keyframes, request)
        assert not response.success and response.message == message
    bad_guess = keyframes_request(7, 6)
    bad_guess.use_initial_guess = True  # and an all-zero quaternion
    bad_guess.initial_guess.rotation.w = 0.0
    response = registrar.call(registrar.register_keyframes, bad_guess)
    assert not response.success and response.message.startswith("initial_guess: invalid rotation")
    assert registrar.received["loop_closures"] == [] and registrar.node.context.ok()


def test_register_clouds_registers_any_two_clouds(registrar):
    source, target, T_target_source = scan_pair(seed=4, offset=(5.0, 1.5), yaw=np.radians(25))
    request = RegisterClouds.Request(source=array_to_pointcloud2(source), target=array_to_pointcloud2(target))
    response = registrar.call(registrar.register_clouds, request)
    assert response.success, response.message
    error = invert(T_target_source) @ transform_to_matrix(response.t_target_source)
    assert np.linalg.norm(error[:3, 3]) < 0.2 and rotation_angle_deg(error[:3, :3]) < 1.0
    assert response.inlier_count > 30 and 0 < response.inlier_ratio <= 1 and response.elapsed_s > 0
    assert np.isnan(response.source_overlap)  # FPFH predicts no overlap
    assert response.message.startswith("fpfh_ransac: ")


def test_register_clouds_errors_are_answers(registrar):
    good = array_to_pointcloud2(np.random.default_rng(0).uniform(-20, 20, (5000, 3)))
    no_z = array_to_pointcloud2(np.zeros((100, 3)))
    no_z.fields = no_z.fields[:2]
    truncated = array_to_pointcloud2(np.ones((100, 3)))
    truncated.data = truncated.data[:-5]
    cases = [
        (no_z, good, "source: PointCloud2 has no field 'z'"),
        (good, truncated, "target: PointCloud2 data is truncated"),
        (good, array_to_pointcloud2(np.ones((10, 3))), "target"),  # too few points
        (good, array_to_pointcloud2(np.zeros((0, 3))), "target"),
    ]
    for source, target, message in cases:
        response = registrar.call(registrar.register_clouds, RegisterClouds.Request(source=source, target=target))
        assert not response.success and response.message.startswith(message), response.message


def test_saved_keyframes_load_into_a_new_node(registrar, ros_context, tmp_path):
    assert registrar.call(registrar.register_keyframes, keyframes_request(7, 6)).loop_closure.accepted
    response = registrar.call(registrar.save_keyframes, Trigger.Request())
    saved = tmp_path / "saved"
    assert response.success and response.message == f"saved 8 keyframes (8 stored) and 1 loops to {saved}"
    assert (saved / "manifest.json").is_file() and len(list((saved / "clouds").glob("*.npy"))) == 4
    with running_registrar(ros_context, {**PARAMETERS, "load_directory": str(saved)}) as loaded:
        pipeline = loaded.node.pipeline
        assert pipeline.keyframes.next_id == 8 and [(loop.source_id, loop.target_id) for loop in pipeline.loops] == [
            (7, 6)
        ]
        assert np.allclose(pipeline.keyframes.poses, registrar.node.pipeline.keyframes.poses)
        again = loaded.call(loaded.register_keyframes, keyframes_request(6, 4))
        assert again.success and again.loop_closure.accepted, again.message


def test_save_errors_are_answers(registrar, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    (result,) = registrar.node.set_parameters([Parameter("save_directory", value=str(blocker / "state"))])
    assert result.successful
    response = registrar.call(registrar.save_keyframes, Trigger.Request())
    assert not response.success and response.message.startswith(f"could not save to {blocker / 'state'}")


def test_a_missing_saved_state_is_a_startup_error(ros_context, tmp_path):
    with pytest.raises(FileNotFoundError, match="is not a saved mapping state: manifest.json is missing"):
        RegistrarNode(
            context=ros_context,
            parameter_overrides=[
                Parameter(name, value=value) for name, value in {**PARAMETERS, "load_directory": str(tmp_path)}.items()
            ],
        )


def test_a_pair_that_cannot_be_registered_is_a_published_rejection(ros_context):
    """Keyframes of 60 points: FPFH refuses them (too few points); the pair is rejected with the reason,
    published without a transform or an overlap cloud, and the node goes on."""
    rng = np.random.default_rng(5)
    with running_registrar(ros_context, PARAMETERS) as harness:
        for i in range(3):
            harness.send_scan(rng.uniform(-10, 10, (60, 3)), 10.0 + i, T_odom_base=truth(i))
        assert wait_for(lambda: harness.node.pipeline.keyframes.next_id == 3), harness.node.summary()
        response = harness.call(harness.register_keyframes, keyframes_request(2, 1))
        assert response.success and not response.loop_closure.accepted
        assert response.message.startswith("rejected: verification failed: ") and "points" in response.message
        assert wait_for(lambda: harness.received["loop_closures"])
        published = harness.received["loop_closures"][0]
        assert published.reason == response.message and published.t_target_source.rotation.w == 1.0
        assert harness.received["overlap_cloud"] == [] and harness.node.context.ok()
