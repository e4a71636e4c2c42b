"""The loop-closure pipeline end to end with real parts: scans -> keyframes -> candidates -> real ICP
verification on a worker thread -> acceptance -> GTSAM pose graph -> events; then save/load, pair
requests and their errors, the odometry sources (stamped stream, KISS-ICP) and queue drops."""

import threading
import time
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest
from registration_scene import scan, street_scene

from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg
from predator_ros.mapping import ConfigError, LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.mapping.candidates import Candidate
from predator_ros.mapping.config import QueueConfig
from predator_ros.mapping.verification_queue import VerificationQueue
from predator_ros.registration import IcpPointToPlane, RegistrationConfig

STEP, SCAN_PERIOD, RANGE = 2.0, 0.2, 30.0  # 10 m/s
CONFIG = with_updates(
    MappingConfig(),
    {
        "keyframe.distance": 1.9,
        "keyframe.backlog_widening": 0.0,  # scans come faster than real time here: ids must not depend on timing
        "keyframe.voxel_size": 0.4,
        "loop.search_radius": 10.0,
        "loop.min_travel": 40.0,
        "loop.min_time_gap": 5.0,
        "loop.max_candidates": 2,
        "loop.min_interval": 3,
        # ICP has no RANSAC stage: it reports no inliers, so those two checks are off for it.
        "acceptance.min_inliers": 0,
        "acceptance.min_inlier_ratio": 0.0,
        "acceptance.min_fitness": 0.5,
        "acceptance.max_rmse": 0.2,
    },
)


def _rectangle_drive():
    """Ground truth around a 30 x 20 m block and 10 m further past the start, and drifting odometry."""
    legs = [
        ((-15, -10), 0.0, 30),
        ((15, -10), np.pi / 2, 20),
        ((15, 10), np.pi, 30),
        ((-15, 10), -np.pi / 2, 20),
        ((-15, -10), 0.0, 10),
    ]
    truth = [
        from_xyz_rpy(x0 + d * np.cos(yaw), y0 + d * np.sin(yaw), 1.7, 0, 0, yaw)
        for (x0, y0), yaw, length in legs
        for d in np.arange(0, length, STEP)
    ]
    bias = from_xyz_rpy(0.02, 0, 0, 0, 0, np.radians(0.1))  # 1 % scale, 0.05 deg/m heading drift
    odometry = [np.eye(4)]
    for a, b in zip(truth[:-1], truth[1:]):
        odometry.append(odometry[-1] @ invert(a) @ b @ bias)
    return truth, odometry


def _encoder(keyframe):
    """Stands in for PredatorRegistration.encode: the verifier checks it got the cached value."""
    return ("encoding", keyframe.id)


class CoarseToFineIcp:
    """Real registration as the injected verifier: point-to-plane ICP from the pipeline's guess."""

    def __init__(self):
        base = dict(voxel_size=0.4, normal_radius=1.0)
        self.coarse = IcpPointToPlane(RegistrationConfig(refine_distance=2.0, **base))
        self.fine = IcpPointToPlane(RegistrationConfig(refine_distance=0.6, **base))
        self.calls = []

    def __call__(self, source, target, init):
        assert source.encoding == _encoder(source) and target.encoding == _encoder(target)
        self.calls.append((source.id, target.id))
        coarse = self.coarse.register(source.points, target.points, init)
        return self.fine.register(source.points, target.points, coarse.T_target_source)


@pytest.fixture(scope="module")
def drive():
    """The rectangle drive fed like the node does: scans on this thread, verification on a worker."""
    world = street_scene(seed=5)
    truth, odometry = _rectangle_drive()
    encoded = Counter()

    def encoder(keyframe):
        encoded[keyframe.id] += 1
        return _encoder(keyframe)

    verifier = CoarseToFineIcp()
    pipeline = LoopClosurePipeline(CONFIG, verifier, encoder)
    loop_events, done = [], threading.Event()

    def worker():
        while not done.is_set() or len(pipeline.queue):
            loop_events.extend(pipeline.verify_pending(max_items=1, timeout=0.05))

    thread = threading.Thread(target=worker)
    thread.start()
    scan_events = [
        pipeline.process_scan(i * SCAN_PERIOD, scan(world, T, RANGE, seed=i), T_odom)
        for i, (T, T_odom) in enumerate(zip(truth, odometry))
    ]
    done.set()
    thread.join(timeout=120)
    assert not thread.is_alive()
    T_first_truth = [invert(truth[0]) @ T for T in truth]  # truth in the odometry frame
    return SimpleNamespace(
        pipeline=pipeline,
        truth=T_first_truth,
        odometry=odometry,
        loops=loop_events,
        scans=scan_events,
        encoded=encoded,
        verifier=verifier,
        world=world,
    )


def _truth_of(drive, keyframe_id):
    return drive.truth[int(round(drive.pipeline.keyframes.stamps[keyframe_id] / SCAN_PERIOD))]


def test_revisit_gives_accepted_loops_close_to_the_truth(drive):
    accepted = [event for event in drive.loops if event.accepted]
    assert accepted, [event.reason for event in drive.loops]
    for event in accepted:
        truth = invert(_truth_of(drive, event.target_id)) @ _truth_of(drive, event.source_id)
        error = invert(truth) @ event.T_target_source
        assert np.linalg.norm(error[:3, 3]) < 0.2 and rotation_angle_deg(error[:3, :3]) < 1.0
        assert event.reason.startswith("accepted: ") and not event.external
        assert event.source.points is not None and event.covariance.shape == (6, 6)
        assert np.all(np.diag(event.covariance) > 0)
        # Loops close the start of the drive: at least min_travel back along the path.
        assert (
            drive.pipeline.keyframes.travelled[event.source_id] - drive.pipeline.keyframes.travelled[event.target_id]
            >= 40.0
        )


def test_pose_graph_correction_beats_odometry_at_the_end(drive):
    pipeline, last = drive.pipeline, drive.pipeline.keyframes.next_id - 1
    truth = _truth_of(drive, last)
    odometry_error = np.linalg.norm(pipeline.keyframes.poses[last][:3, 3] - truth[:3, 3])
    corrected_error = np.linalg.norm(pipeline.positions()[last] - truth[:3, 3])
    assert odometry_error > 0.8
    assert corrected_error < 0.3 * odometry_error
    stamps, T_map_base = pipeline.path()
    assert len(stamps) == len(T_map_base) == last + 1
    assert np.allclose(pipeline.T_map_odom() @ pipeline.keyframes.poses[last], T_map_base[last])


def test_events_and_counters_agree(drive):
    stats = drive.pipeline.stats.as_dict()
    keyframes = [k for events in drive.scans for k in events.keyframes]
    assert stats["counts"]["scans"] == len(drive.truth)
    assert stats["counts"]["keyframes"] == len(keyframes) == drive.pipeline.keyframes.next_id
    assert [k.id for k in keyframes] == list(range(len(keyframes)))
    assert stats["counts"]["candidates"] == sum(len(events.candidates) for events in drive.scans)
    assert stats["counts"]["verified"] == len(drive.loops) == len(drive.verifier.calls)
    assert stats["counts"]["accepted"] == sum(e.accepted for e in drive.loops) == len(drive.pipeline.loops)
    # Keyframes right after an accepted loop search nothing, or their queued candidates are skipped.
    assert stats["counts"].get("suppressed", 0) + stats["dropped"].get("suppressed_after_loop", 0) >= 1
    # Every candidate is verified or dropped for a counted reason (a slow worker may also overflow the queue).
    dropped = sum(
        v
        for k, v in stats["dropped"].items()
        if k.startswith(("suppressed_after_loop", "queue_full", "evicted_before_verification"))
    )
    assert stats["counts"]["candidates"] == stats["counts"]["verified"] + dropped
    assert {"voxelise", "candidates", "verify", "encode"} <= set(stats["timings"])


def test_each_keyframe_is_encoded_once(drive):
    involved = {i for pair in drive.verifier.calls for i in pair}
    assert set(drive.encoded) == involved and set(drive.encoded.values()) == {1}


@pytest.fixture
def reloaded(drive, tmp_path):
    """A pipeline loaded from a save of the drive, so tests may change it without touching `drive`."""
    drive.pipeline.save(tmp_path / "state")
    return LoopClosurePipeline.load(tmp_path / "state", drive.verifier, _encoder)


def test_save_load_round_trip(drive, reloaded):
    original, loaded = drive.pipeline, reloaded
    assert loaded.config == original.config
    assert loaded.keyframes.next_id == original.keyframes.next_id
    assert np.allclose(loaded.keyframes.poses, original.keyframes.poses)
    assert np.allclose(loaded.keyframes.stamps, original.keyframes.stamps)
    for a, b in zip(loaded.keyframes.stored(), original.keyframes.stored(), strict=True):
        assert a.id == b.id and np.allclose(a.points, b.points, atol=1e-5)
    assert [(loop.source_id, loop.target_id) for loop in loaded.loops] == [
        (loop.source_id, loop.target_id) for loop in original.loops
    ]
    assert np.allclose(loaded.loops[0].T_target_source, original.loops[0].T_target_source)
    assert np.allclose(loaded.positions(), original.positions(), atol=1e-3)
    assert np.allclose(loaded.T_map_odom(), original.T_map_odom(), atol=1e-3)
    matched = [original.pose_graph.edge_matched(i) for i in range(original.keyframes.next_id)]
    assert any(matched)  # edges re-measured by ICP (an odometry topic, pose_graph.odometry_edges 'auto')
    assert [loaded.pose_graph.edge_matched(i) for i in range(loaded.keyframes.next_id)] == matched


def test_pair_requests_are_verified_or_explained(reloaded):
    loop = reloaded.loops[0]
    outcome = reloaded.verify_pair(loop.source_id, loop.target_id)
    assert outcome.success and outcome.event.external and outcome.event.accepted, outcome.message
    assert np.allclose(outcome.event.T_target_source, loop.T_target_source, atol=0.05)
    assert reloaded.loops[-1] is outcome.event  # an accepted external loop joins the graph too
    for source, target, message in [
        (3, 3, "same keyframe 3"),
        (3, 999, "unknown keyframe id 999"),
        (-1, 3, "unknown keyframe id -1"),
    ]:
        outcome = reloaded.verify_pair(source, target)
        assert not outcome.success and message in outcome.message and outcome.event is None


def test_pair_request_with_a_wrong_guess_is_rejected_with_reasons(reloaded):
    loop = reloaded.loops[0]
    wrong = loop.T_target_source @ from_xyz_rpy(6.0, -4.0, 0.0, 0.0, 0.0, np.radians(40))
    outcome = reloaded.verify_pair(loop.source_id, loop.target_id, wrong)
    assert outcome.success and not outcome.event.accepted, outcome.message
    assert outcome.message.startswith("rejected: ") and outcome.event.reason == outcome.message
    far = reloaded.verify_pair(25, 0)  # opposite corners of the block: little overlap
    assert far.success and not far.event.accepted, far.message


def test_evicted_keyframes_give_a_message_not_an_exception(drive, tmp_path):
    drive.pipeline.save(tmp_path / "state")
    small = with_updates(CONFIG, {"keyframe.max_count": 10, "keyframe.max_clouds": 5, "keyframe.max_encodings": 2})
    loaded = LoopClosurePipeline.load(tmp_path / "state", drive.verifier, _encoder, config=small)
    newest = loaded.keyframes.next_id - 1
    assert "keyframe 0 was evicted" in loaded.verify_pair(newest, 0).message
    assert f"cloud of keyframe {newest - 7} was evicted" in loaded.verify_pair(newest, newest - 7).message


def test_the_worker_may_pause_a_verification_between_its_encoding_and_its_registration(reloaded):
    """The node pauses there while its odometry is behind (registrar_node._wait_for_odometry): each half of a
    verification is about a second of both cores on 64 beams."""
    loop, calls = reloaded.loops[0], []
    verifier, encoder = reloaded.verifier, reloaded.encoder

    def registering(source, target, init):
        calls.append("register")
        return verifier(source, target, init)

    def encoding(keyframe):
        calls.append("encode")
        return encoder(keyframe)

    reloaded.verifier, reloaded.encoder = registering, encoding
    reloaded.queue.put_all([Candidate(loop.source_id, loop.target_id, float("nan"), external=True)])
    (event, *_) = reloaded.verify_pending(max_items=1, pause=lambda: calls.append("pause"))
    assert calls == ["encode", "encode", "pause", "register"] and event.accepted, calls


def test_a_failing_verifier_rejects_the_pair_and_mapping_goes_on(reloaded):
    def broken(source, target, init):
        raise RuntimeError("CUDA out of memory")

    reloaded.verifier = broken
    outcome = reloaded.verify_pair(reloaded.loops[0].source_id, reloaded.loops[0].target_id)
    assert outcome.success and not outcome.event.accepted
    assert "verification failed: RuntimeError('CUDA out of memory')" in outcome.message
    assert reloaded.stats.rejected == {"verification_error": 1}


def test_stamped_odometry_stream_is_interpolated_and_drops_counted():
    points = street_scene(seed=1, half_extent=20.0, buildings=10, poles=10)
    pipeline = LoopClosurePipeline(with_updates(CONFIG, {"pose_graph.enabled": False}), CoarseToFineIcp())
    pipeline.add_odometry(0.0, np.eye(4))
    assert pipeline.process_scan(0.05, scan(points, np.eye(4), 15.0)).keyframes == []  # waits for odometry
    events = pipeline.add_odometry(0.1, from_xyz_rpy(2.0, 0, 0, 0, 0, 0))
    assert len(events.keyframes) == 1 and np.allclose(events.keyframes[0].T_odom_base[:3, 3], [1.0, 0, 0])
    assert pipeline.process_scan(0.2, np.zeros((0, 3))).dropped == [(0.2, "empty_scan")]
    assert pipeline.process_scan(0.3, np.full((5, 3), np.nan)).dropped == [(0.3, "empty_scan")]
    assert pipeline.process_scan(0.4, np.zeros((5, 2))).dropped == [(0.4, "bad_shape")]
    pipeline.process_scan(0.5, scan(points, np.eye(4), 15.0))  # odometry never comes
    events = pipeline.process_scan(0.5 + CONFIG.odometry.hold_time + 0.5, scan(points, np.eye(4), 15.0))
    assert (0.5, "no_odometry") in events.dropped
    assert pipeline.stats.dropped == {"empty_scan": 2, "bad_shape": 1, "no_odometry": 1}


def test_kiss_icp_source_needs_no_odometry():
    world = street_scene(seed=3)
    config = with_updates(
        CONFIG,
        {"odometry.source": "kiss_icp", "odometry.kiss_icp_voxel_size": 0.5, "odometry.kiss_icp_max_range": RANGE},
    )
    pipeline = LoopClosurePipeline(config, CoarseToFineIcp())
    truth = [from_xyz_rpy(-10 + 0.5 * i, 0, 1.7, 0, 0, 0) for i in range(21)]  # 10 m at 0.5 m per scan
    keyframes = [
        k for i, T in enumerate(truth) for k in pipeline.process_scan(0.1 * i, scan(world, T, RANGE, seed=i)).keyframes
    ]
    assert [k.id for k in keyframes] == [0, 1, 2, 3, 4, 5]  # every 2 m (keyframe.distance 1.9 m)
    assert np.allclose(keyframes[-1].T_odom_base[:3, 3], [10.0, 0, 0], atol=0.1)
    # KISS-ICP's motion is scan matching: its edges get matched_sigma_rotation_deg, not a topic's heading noise.
    assert [pipeline.pose_graph.edge_matched(i) for i in range(1, 6)] == [True] * 5


def test_full_queue_drops_by_policy_and_counts():
    config = with_updates(
        CONFIG,
        {
            "queue.size": 2,
            "loop.min_travel": 0.0,
            "loop.min_time_gap": 0.0,
            "loop.max_candidates": 3,
            "loop.min_interval": 0,
            "keyframe.distance": 0.5,
        },
    )
    cloud = np.random.default_rng(0).uniform(-5, 5, (300, 3))
    for policy, kept in (("drop_oldest", [(4, 2), (4, 1)]), ("drop_newest", [(1, 0), (2, 1)])):
        pipeline = LoopClosurePipeline(with_updates(config, {"queue.drop_policy": policy}), CoarseToFineIcp())
        dropped = []
        for i in range(5):  # keyframes on a line 1 m apart: each finds up to 3 earlier ones
            dropped += pipeline.process_scan(float(i), cloud, from_xyz_rpy(float(i), 0, 0, 0, 0, 0)).queue_dropped
        queued = pipeline.queue.clear()
        assert [(c.source_id, c.target_id) for c in queued] == kept
        assert len(dropped) == 1 + 2 + 3 + 3 - 2 and pipeline.stats.dropped[f"queue_full_{policy}"] == len(dropped)


def test_a_crowded_queue_keeps_a_candidate_of_every_revisit():
    """A long revisit floods a queue of 4: 'drop_oldest' flushes the earlier revisit (it would close no loop),
    'drop_crowded' drops that revisit's older candidates first and keeps its newest; a request from a service stays."""
    earlier = [Candidate(100 + i, 10 + i, 3.0) for i in range(2)]
    request = Candidate(150, 60, float("nan"), external=True)
    flood = [Candidate(200 + i, 40 + i, 3.0) for i in range(6)]
    for policy, kept in (
        ("drop_oldest", [(202, 42), (203, 43), (204, 44), (205, 45)]),
        ("drop_crowded", [(101, 11), (150, 60), (204, 44), (205, 45)]),
    ):
        queue = VerificationQueue(QueueConfig(size=4, drop_policy=policy))
        dropped = queue.put_all([*earlier, request, *flood])
        assert [(c.source_id, c.target_id) for c in queue.clear()] == kept and len(dropped) == 5


def test_runtime_reconfigure_applies_or_refuses(reloaded):
    reloaded.reconfigure(with_updates(reloaded.config, {"loop.search_radius": 40.0, "queue.size": 4}))
    assert reloaded.search.config.search_radius == 40.0 and reloaded.queue.config.size == 4
    with pytest.raises(ConfigError, match="pose_graph.* cannot change at runtime"):
        reloaded.reconfigure(with_updates(reloaded.config, {"pose_graph.kernel_width": 5.0}))
    assert reloaded.config.loop.search_radius == 40.0  # the refused change left the rest alone


def test_loading_a_bad_directory_says_what_is_wrong(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a saved mapping state: manifest.json is missing"):
        LoopClosurePipeline.load(tmp_path, CoarseToFineIcp())
    (tmp_path / "manifest.json").write_text("{truncated")
    with pytest.raises(ValueError, match="manifest.json is damaged"):
        LoopClosurePipeline.load(tmp_path, CoarseToFineIcp(), config=CONFIG)


def _keyframes_around_a_busy_verification(config) -> tuple[np.ndarray, Counter]:
    """Keyframe positions and counters of a straight drive at 0.5 m per scan: 9 scans, then one verification during
    which 40 scans arrive (20 m), then 20 more scans."""
    cloud = np.random.default_rng(0).uniform(-5, 5, (300, 3))
    positions = iter(np.arange(0.0, 60.0, 0.5))

    def feed(scans):
        for _ in range(scans):
            x = next(positions)
            pipeline.process_scan(x, cloud, from_xyz_rpy(x, 0, 0, 0, 0, 0))

    def busy_verifier(source, target, init):
        feed(40)
        return CoarseToFineIcp()(source, target, init)

    pipeline = LoopClosurePipeline(config, busy_verifier)
    feed(9)  # keyframes at 0, 2 and 4 m (keyframe.distance 1.9 m); the one at 4 m has a candidate
    assert len(pipeline.verify_pending(max_items=1)) == 1
    feed(20)
    return pipeline.keyframes.poses[:, 0, 3], pipeline.stats.counts


def test_keyframes_spread_out_while_the_worker_is_busy_and_not_otherwise():
    """While one candidate is verified, each keyframe waiting for its edge widens the next one's spacing by
    keyframe.distance (backlog_widening 1); once it is done the spacing is the configured one again. Offline order
    (scan, then verify) never widens; 0 keeps the spacing fixed."""
    config = with_updates(
        CONFIG,
        {
            "keyframe.backlog_widening": 1.0,
            "loop.min_travel": 0.0,
            "loop.min_time_gap": 0.0,
            "loop.max_candidates": 1,
            "loop.min_interval": 0,
        },
    )
    x, counts = _keyframes_around_a_busy_verification(config)
    assert list(x) == [0, 2, 4, 6, 10, 16, 24, 26, 28, 30, 32, 34]  # 2 m, then >= 3.8, 5.7, 7.6 m, then 2 m
    assert counts["keyframes_deferred_worker_busy"] == 4 + 8 + 12  # scans 2 m or more past the last keyframe
    x, counts = _keyframes_around_a_busy_verification(with_updates(config, {"keyframe.backlog_widening": 0.0}))
    assert np.allclose(np.diff(x), 2.0) and "keyframes_deferred_worker_busy" not in counts


def test_an_idle_worker_measures_each_new_edge_at_once_so_spacing_stays_fixed():
    """A worker waiting for candidates is woken by a new keyframe's edge (VerificationQueue.wake), so at 10 Hz with
    no candidates no keyframe waits for it and none is deferred."""
    config = with_updates(CONFIG, {"keyframe.backlog_widening": 1.0, "loop.min_travel": 1000.0})
    pipeline = LoopClosurePipeline(config, CoarseToFineIcp())
    world = street_scene(seed=5)
    clouds = [scan(world, from_xyz_rpy(2.0 * i - 10, 0, 1.7, 0, 0, 0), RANGE, seed=i) for i in range(10)]
    done = threading.Event()

    def worker():
        while not done.is_set():
            pipeline.verify_pending(max_items=1, timeout=30.0)  # only a wake ends this wait early

    thread = threading.Thread(target=worker)
    thread.start()
    try:
        for i, cloud in enumerate(clouds):
            pipeline.process_scan(0.1 * i, cloud, from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0))
            time.sleep(0.1)
        # The last edge's ICP may outlast 0.1 s on a loaded machine: wait for it, well inside the worker's
        # 30 s timeout (an edge measured only on that timeout would fail this).
        deadline = time.monotonic() + 10.0
        while pipeline.stats.counts.get("edges_icp", 0) < 9 and time.monotonic() < deadline:
            time.sleep(0.05)
        measured = pipeline.stats.counts["edges_icp"]  # before the wake that stops the worker
    finally:
        done.set()
        pipeline.queue.wake()
        thread.join(timeout=60)
    assert not thread.is_alive()
    assert pipeline.keyframes.next_id == 10 and "keyframes_deferred_worker_busy" not in pipeline.stats.counts
    assert measured == 9
