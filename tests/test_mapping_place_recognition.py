"""Place recognition: yaw-invariant top-k retrieval of an opposite-direction revisit, candidates from
both sources deduplicated (retrieval unaffected by drift), bounded descriptors, and relocalization
with the shipped PREDATOR weights inside and outside the mapped area."""

import dataclasses

import numpy as np
import pytest
from registration_scene import scan, street_scene

from predator_ros.data.synthetic import plan_drive
from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.mapping.candidates import Candidate, merge
from predator_ros.mapping.place_recognition import PlaceRecognition, ScanContext, ScanContextIndex
from predator_ros.mapping.relocalization import Relocalizer
from predator_ros.registration import IcpPointToPlane

STEP = 2.0


def _out_and_back():
    """True poses along a street (x from -40 to 40, lane y = -2) and back the other way (lane y = +2)."""
    xs = np.arange(-40.0, 40.0 + STEP / 2, STEP)
    out = [from_xyz_rpy(x, -2.0, 1.7, 0, 0, 0.0) for x in xs]
    back = [from_xyz_rpy(x, 2.0, 1.7, 0, 0, np.pi) for x in xs[::-1]]
    return out + back


def _drifting(truth, yaw_per_step_deg: float):
    """Odometry that turns a little too much at every step: far off on the way back."""
    odometry = [truth[0]]
    for a, b in zip(truth[:-1], truth[1:]):
        odometry.append(odometry[-1] @ invert(a) @ b @ from_xyz_rpy(0, 0, 0, 0, 0, np.radians(yaw_per_step_deg)))
    return odometry


@pytest.fixture(scope="module")
def street():
    world = street_scene(seed=3)
    truth = _out_and_back()
    return truth, [scan(world, T, 30.0, seed=i) for i, T in enumerate(truth)]


def _config(**loop):
    return with_updates(
        MappingConfig(),
        {
            "keyframe.distance": 1.9,
            "keyframe.voxel_size": 0.4,
            "loop.search_radius": 10.0,
            "loop.min_travel": 30.0,
            "loop.min_time_gap": 0.0,
            "loop.min_interval": 0,
            "loop.max_candidates": 2,
            "loop.place_recognition_top_k": 3,
            "loop.place_recognition_local_map": 3,
            "loop.place_recognition_max_distance": 0.5,
            **{f"loop.{k}": v for k, v in loop.items()},
        },
    )


def test_scan_context_distance_ignores_yaw_and_tells_places_apart(street):
    truth, scans = street
    descriptor = ScanContext()
    here = descriptor.describe(scans[10])
    turned = descriptor.describe(scans[10] @ from_xyz_rpy(0, 0, 0, 0, 0, np.radians(150))[:3, :3].T)
    elsewhere = descriptor.describe(scans[35])
    distance, shift = descriptor.distances(here, np.stack([turned, elsewhere]))
    assert distance[0] < 0.05 < distance[1]
    assert abs(shift[0] * 360 / descriptor.sectors - 150) <= 360 / descriptor.sectors  # the yaw, to a sector


def test_top_k_retrieval_finds_the_opposite_direction_revisit(street):
    truth, scans = street
    places = PlaceRecognition("scan_context", local_map=3, capacity=1000)
    config = _config().loop
    positions = np.array([T[:3, 3] for T in truth])
    half, hits, queries = len(truth) // 2, 0, 0
    for i, (T, points) in enumerate(zip(truth, scans)):
        handle = places.describe(i, T, points)
        places.add(i, handle)
        x = T[0, 3]
        if i >= half and -30 <= x <= 10:  # on the way back, at least 50 m from the turn, 3 keyframes stacked
            allowed = np.arange(i) < half  # the earlier pass only
            found = places.find(i, handle, allowed, positions, config)
            queries += 1
            hits += any(abs(positions[c.target_id, 0] - x) <= 6.0 for c in found)  # the same place, 4 m aside
            assert all(c.origin == "place_recognition" and c.source_id == i for c in found)
    assert queries >= 10 and hits == queries


def test_retrieval_candidates_merge_with_radius_candidates_without_duplicates():
    radius = [Candidate(50, 10, 1.0), Candidate(50, 11, 2.0)]
    retrieved = [
        Candidate(50, 11, 2.0, origin="place_recognition"),
        Candidate(50, 30, 80.0, origin="place_recognition"),
    ]
    merged = merge(radius, retrieved)
    assert [(c.target_id, c.origin) for c in merged] == [(10, "radius"), (11, "radius"), (30, "place_recognition")]


@pytest.mark.parametrize("drift_deg", [0.0, 1.5])
def test_pipeline_proposes_both_sources_once_each_and_retrieval_survives_drift(street, drift_deg):
    truth, scans = street
    odometry = _drifting(truth, drift_deg)
    icp = IcpPointToPlane()
    # The odometry is taken as it is: re-measured edges would remove this drift before the radius search sees it.
    config = with_updates(_config(place_recognition="scan_context"), {"pose_graph.odometry_edges": "odometry"})
    pipeline = LoopClosurePipeline(
        config, lambda source, target, init: icp.register(source.points, target.points, init)
    )
    candidates = []
    for i, (T, points) in enumerate(zip(odometry, scans)):
        candidates += pipeline.process_scan(i * 0.1, points, T).candidates
    pairs = [(c.source_id, c.target_id) for c in candidates]
    assert len(pairs) == len(set(pairs))  # each pair proposed once
    truth_x = np.array([T[0, 3] for T in truth])
    back = len(truth) // 2 + 5  # on the way back, past the turn
    retrieved = [c for c in candidates if c.origin == "place_recognition" and c.source_id >= back]
    true_revisits = [c for c in retrieved if abs(truth_x[c.source_id] - truth_x[c.target_id]) <= 6.0]
    assert len({c.source_id for c in true_revisits}) >= 0.8 * (len(truth) - back - 15)  # most keyframes find it
    by_radius = [c for c in candidates if c.origin == "radius" and truth_x[c.source_id] <= -10.0]
    if drift_deg:  # 1.5 deg a step: 50 m after the turn the estimate is tens of metres off, beyond the radius
        assert not [c for c in by_radius if abs(truth_x[c.source_id] - truth_x[c.target_id]) <= 6.0]
    else:
        assert len(by_radius) >= 10
    travelled = pipeline.keyframes.travelled
    assert all(travelled[c.source_id] - travelled[c.target_id] >= 30.0 for c in candidates)  # the same gating


def test_descriptors_stay_within_capacity_on_a_long_stream():
    index = ScanContextIndex(capacity=7)
    rng = np.random.default_rng(0)
    for i in range(500):
        index.add(i, index.describe(i, rng.uniform(-30, 30, (50, 3))))
    assert len(index) == 7 and sorted(index.ids.tolist()) == list(range(493, 500))
    allowed = np.ones(500, dtype=bool)
    assert {
        m.target_id for m in index.query(index.describe(0, rng.uniform(-30, 30, (50, 3))), allowed, 10, 1.0)
    } <= set(range(493, 500))


def test_pipeline_caps_hold_on_a_long_stream():
    config = with_updates(
        _config(place_recognition="scan_context"),
        {
            "keyframe.max_count": 30,
            "keyframe.max_clouds": 20,
            "keyframe.max_encodings": 5,
            "keyframe.distance": 0.05,
            "pose_graph.enabled": False,
        },
    )
    pipeline = LoopClosurePipeline(config, lambda source, target, init: None, lambda keyframe: keyframe.id)
    rng = np.random.default_rng(1)
    for i in range(1500):
        pipeline.process_scan(i * 0.1, rng.uniform(-20, 20, (40, 3)), from_xyz_rpy(0.1 * i, 0, 0, 0, 0, 0))
        if i % 50 == 0:
            for keyframe in pipeline.keyframes.stored()[-10:]:  # as the verifier does: on a snapshot
                pipeline.encode_keyframe(dataclasses.replace(keyframe))
    assert pipeline.keyframes.next_id == 1500
    assert len(pipeline.keyframes) == 30 and int(pipeline.keyframes.has_cloud().sum()) == 20
    assert sum(k.encoding is not None for k in pipeline.keyframes.stored()) <= 5
    assert len(pipeline.places.index) == 20


# ---- relocalization with the shipped PREDATOR weights ---------------------------------------------------------


@pytest.fixture(scope="module")
def mapped_drive():
    """A map of the first 70 scans (every 2nd, true poses) of a drive whose later scans revisit it the other way."""
    from predator_ros.mapping.verifiers import build_verification

    drive = plan_drive(4242, 200, "suburb", 32, 1.5, 1)
    verification = build_verification("predator")
    pipeline = LoopClosurePipeline(MappingConfig(), verification.verifier, verification.encoder)
    for i in range(0, 70, 2):
        pipeline.process_scan(float(drive.times[i]), drive.scan(i)[:, :3], drive.poses[i])
    return drive, pipeline


@pytest.mark.parametrize("query", [99, 110])
def test_relocalize_inside_the_map(mapped_drive, query):
    drive, pipeline = mapped_drive
    found = Relocalizer(pipeline)(drive.scan(query)[:, :3])
    assert found.found, found.tried
    error = invert(drive.poses[query]) @ found.T_map_base
    assert np.linalg.norm(error[:3, 3]) < 0.5 and rotation_angle_deg(error[:3, :3]) < 2.0
    assert found.evidence["num_inliers"] >= pipeline.config.acceptance.min_inliers
    assert np.linalg.norm(drive.poses[found.keyframe_id * 2][:3, 3] - drive.poses[query][:3, 3]) < 30.0


def test_relocalize_outside_the_map_is_not_found(mapped_drive):
    _, pipeline = mapped_drive
    elsewhere = plan_drive(777, 5, "grid", 32, 1.5, 0)
    lost = Relocalizer(pipeline)(elsewhere.scan(2)[:, :3])
    assert not lost.found and lost.T_map_base is None and lost.keyframe_id is None
    assert lost.reason.startswith("not found")


def test_a_second_session_in_its_own_frame_finds_the_loaded_map(street, tmp_path):
    """Keyframes loaded from a saved map are described on the first new scan; the new session's
    odometry frame is 300 m and 120 deg off the map's, and retrieval still finds the revisits."""
    truth, scans = street
    half = len(truth) // 2
    icp = IcpPointToPlane()
    verifier = lambda source, target, init: icp.register(source.points, target.points, init)  # noqa: E731
    config = _config(place_recognition="scan_context")
    first = LoopClosurePipeline(config, verifier)
    for i in range(half):
        first.process_scan(i * 0.1, scans[i], truth[i])
    first.save(tmp_path / "map")
    second = LoopClosurePipeline.load(tmp_path / "map", verifier)
    unknown = from_xyz_rpy(300.0, -200.0, 5.0, 0, 0, np.radians(120))  # the new odometry frame, never told
    candidates = []
    for i in range(half, len(truth)):
        candidates += second.process_scan(100 + i * 0.1, scans[i], unknown @ truth[i]).candidates
    truth_x = np.array([T[0, 3] for T in truth])
    to_map = [c for c in candidates if c.target_id < half]
    assert to_map and all(c.origin == "place_recognition" for c in to_map)  # the radius search cannot see them
    revisits = {c.source_id for c in to_map if abs(truth_x[c.source_id] - truth_x[c.target_id]) <= 6.0}
    assert len(revisits) >= 0.6 * (half - 15)
