"""Keyframe selection by motion, and the eviction order: encodings, then clouds, then keyframes."""

import numpy as np

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.mapping.config import KeyframeConfig
from predator_ros.mapping.keyframes import Eviction, KeyframeBuffer


def _cloud(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-10, 10, (500, 3))


def test_new_keyframe_on_distance_or_angle_only():
    buffer = KeyframeBuffer(KeyframeConfig(distance=1.5, angle_deg=15.0))
    assert buffer.should_add(np.eye(4))  # the first scan always
    buffer.add(0.0, np.eye(4), _cloud(0))
    assert not buffer.should_add(from_xyz_rpy(1.4, 0, 0, 0, 0, np.radians(14)))
    assert buffer.should_add(from_xyz_rpy(1.6, 0, 0, 0, 0, 0))
    assert buffer.should_add(from_xyz_rpy(0, 0, 0, 0, 0, np.radians(16)))
    assert buffer.should_add(from_xyz_rpy(0, 0, 0, np.radians(16), 0, 0))  # roll counts too


def test_keyframe_stores_voxelised_cloud_and_path_length():
    buffer = KeyframeBuffer(KeyframeConfig(voxel_size=2.0))
    buffer.add(0.0, np.eye(4), _cloud(0))
    keyframe, _ = buffer.add(1.0, from_xyz_rpy(3, 4, 0, 0, 0, 0), _cloud(1))
    assert len(keyframe.points) < 500  # 20^3 m cube at 2 m voxels: at most 1000 cells, 500 points collide
    assert keyframe.travelled == 5.0 and buffer.travelled.tolist() == [0.0, 5.0]
    assert keyframe.id == 1 and buffer.stamps.tolist() == [0.0, 1.0]


def test_eviction_order_encodings_then_clouds_then_keyframes_and_reports():
    buffer = KeyframeBuffer(KeyframeConfig(max_encodings=2, max_clouds=3, max_count=4))
    all_evicted = []
    for i in range(6):
        keyframe, evicted = buffer.add(float(i), from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0), _cloud(i))
        all_evicted += evicted
        all_evicted += buffer.set_encoding(keyframe.id, f"encoding-{i}")
    # Encodings go first (oldest first), clouds once more than 3 keep one, records beyond 4.
    assert all_evicted[0] == Eviction(0, "encoding")
    for keyframe_id in (0, 1):
        order = [all_evicted.index(Eviction(keyframe_id, what)) for what in ("encoding", "cloud", "keyframe")]
        assert order == sorted(order)
    assert buffer.evictions == {"encoding": 4, "cloud": 3, "keyframe": 2}
    assert [k.id for k in buffer.stored()] == [2, 3, 4, 5]
    assert [k.encoding is not None for k in buffer.stored()] == [False, False, True, True]
    assert buffer.has_cloud().tolist() == [False, False, False, True, True, True]
    assert len(buffer.poses) == 6  # the trajectory outlives the records


def test_lookup_explains_unknown_and_evicted_ids():
    buffer = KeyframeBuffer(KeyframeConfig(max_encodings=1, max_clouds=2, max_count=3))
    for i in range(5):
        buffer.add(float(i), from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0), _cloud(i))
    assert buffer.lookup(4).ok and buffer.lookup(4).reason == ""
    assert "unknown keyframe id 7" in buffer.lookup(7).reason
    assert "unknown keyframe id -1" in buffer.lookup(-1).reason
    assert "keyframe 0 was evicted" in buffer.lookup(0).reason
    assert "the cloud of keyframe 2 was evicted" in buffer.lookup(2).reason
    assert buffer.lookup(2, need_cloud=False).ok  # the record (pose, stamp) is still there
