"""Loop candidate search: radius, recent past excluded by travel AND time, count cap, suppression; a revisit
beyond the old radius, and the loops a revisit adds (real ICP verification, real pose graph)."""

import numpy as np
import pytest
from registration_scene import scan, street_scene

from predator_ros.geometry.transforms import from_xyz_rpy, invert, rotation_angle_deg
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.mapping.candidates import CandidateSearch
from predator_ros.mapping.config import LoopConfig
from predator_ros.registration import IcpPointToPlane


def _out_and_back(count: int = 60, step: float = 2.0):
    """Keyframes along x and back along a parallel lane 3 m over: positions, stamps, path lengths."""
    half = count // 2
    x = np.r_[np.arange(half) * step, (half - 1 - np.arange(count - half)) * step]
    y = np.r_[np.zeros(half), np.full(count - half, 3.0)]
    positions = np.stack([x, y, np.zeros(count)], axis=1)
    return positions, np.arange(count, dtype=float), np.arange(count) * step


def test_finds_closest_old_keyframes_only():
    positions, stamps, travelled = _out_and_back()
    search = CandidateSearch(LoopConfig(search_radius=10.0, min_travel=20.0, min_time_gap=5.0, max_candidates=3))
    verifiable = np.ones(len(positions), dtype=bool)
    query = 45  # on the way back, above keyframe 14
    candidates = search.find(query, positions, stamps, travelled, verifiable)
    assert [c.target_id for c in candidates] == [14, 13, 15]
    assert all(c.source_id == query and not c.external for c in candidates)
    assert candidates[0].distance == 3.0 and candidates[0].distance <= candidates[1].distance
    # Neighbours along the way back (44, 46, ...) are within the radius but too recent.
    assert all(travelled[query] - travelled[c.target_id] >= 20.0 for c in candidates)


def test_recent_past_excluded_by_travel_and_by_time():
    positions, stamps, travelled = _out_and_back()
    verifiable = np.ones(len(positions), dtype=bool)
    by_time = CandidateSearch(LoopConfig(search_radius=10.0, min_travel=0.0, min_time_gap=1000.0))
    assert by_time.find(45, positions, stamps, travelled, verifiable) == []
    by_travel = CandidateSearch(LoopConfig(search_radius=10.0, min_travel=1000.0, min_time_gap=0.0))
    assert by_travel.find(45, positions, stamps, travelled, verifiable) == []
    # A robot standing still: time passes, no travel; min_travel still keeps its own keyframes out.
    still = CandidateSearch(LoopConfig(search_radius=10.0, min_travel=5.0, min_time_gap=0.0))
    assert still.find(3, np.zeros((4, 3)), np.arange(4.0) * 100, np.zeros(4), np.ones(4, bool)) == []


def test_keyframes_without_cloud_are_skipped():
    positions, stamps, travelled = _out_and_back()
    verifiable = np.ones(len(positions), dtype=bool)
    verifiable[14] = False
    search = CandidateSearch(LoopConfig(search_radius=10.0, min_travel=20.0, min_time_gap=5.0, max_candidates=3))
    assert 14 not in [c.target_id for c in search.find(45, positions, stamps, travelled, verifiable)]


def test_tree_and_tail_agree_with_brute_force_over_thousands():
    rng = np.random.default_rng(0)
    count = 3000
    positions = np.cumsum(rng.normal(0, 1.0, (count, 3)) * [1, 1, 0.05], axis=0)
    stamps, travelled = (
        np.arange(count, dtype=float),
        np.r_[0, np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))],
    )
    verifiable = rng.random(count) > 0.1
    config = LoopConfig(
        search_radius=8.0, search_radius_growth=0.0, min_travel=30.0, min_time_gap=10.0, max_candidates=100
    )
    search = CandidateSearch(config)
    for query in range(1, count, 7):  # the tree is rebuilt along the way as the tail grows
        if query == 1500:
            positions = positions + 0.5  # e.g. after a pose-graph optimisation
            search.positions_changed()
        found = [c.target_id for c in search.find(query, positions, stamps, travelled, verifiable)]
        distance = np.linalg.norm(positions[:query] - positions[query], axis=1)
        ids = np.flatnonzero(
            (distance <= 8.0)
            & (travelled[query] - travelled[:query] >= 30.0)
            & (stamps[query] - stamps[:query] >= 10.0)
            & verifiable[:query]
        )
        assert len(found) == min(len(ids), 100) and set(found) <= set(ids.tolist())  # capped, all eligible
        if len(ids) <= 100:
            assert sorted(found) == ids.tolist()


def test_radius_grows_with_the_unanchored_path_for_drift():
    # A revisit 20 m off in the odometry estimate: beyond the base radius, within the grown one.
    positions, stamps, travelled = _out_and_back()
    positions[30:, 1] += 17.0
    verifiable = np.ones(len(positions), dtype=bool)
    fixed = CandidateSearch(LoopConfig(search_radius=10.0, search_radius_growth=0.0, min_travel=20.0, min_time_gap=5.0))
    assert fixed.find(45, positions, stamps, travelled, verifiable) == []
    growing = CandidateSearch(
        LoopConfig(
            search_radius=10.0, search_radius_growth=0.2, max_search_radius=30.0, min_travel=20.0, min_time_gap=5.0
        )
    )
    assert growing.radii(45, travelled)[14] == pytest.approx(22.4)  # 10 m + 0.2 x 62 m
    assert [c.target_id for c in growing.find(45, positions, stamps, travelled, verifiable)][0] == 14
    growing.loop_accepted(44, 15)  # a loop just re-anchored the estimate: 2 m since, 10.4 m
    assert (
        growing.radii(45, travelled)[14] == pytest.approx(10.4)
        and growing.find(45, positions, stamps, travelled, verifiable) == []
    )


def test_min_interval_suppression():
    search = CandidateSearch(LoopConfig(min_interval=5))
    assert not search.suppressed(10)
    search.loop_accepted(6, 0)
    assert search.suppressed(10) and search.suppressed(8, target_id=40)
    assert not search.suppressed(11)
    # the loops' own keyframe: another candidate to a place closed is dropped, one to another pass is not
    assert not search.suppressed(6, target_id=40)
    search.loop_accepted(6, 40)
    assert search.suppressed(6, target_id=3) and search.suppressed(6, target_id=42)
    search.loop_accepted(4, 90)  # an older keyframe's loop, verified late, changes nothing
    assert search.suppressed(10) and not search.suppressed(11)


def test_closed_recently_names_the_places_of_the_newest_loops():
    """What a multi-session pipeline keeps right after a loop: candidates into another session's places
    that loop did not close (the search itself is suppressed, as above)."""
    search = CandidateSearch(LoopConfig(min_interval=5))
    assert not search.closed_recently(3)
    search.loop_accepted(149, 69)
    assert search.suppressed(153) and search.closed_recently(66) and search.closed_recently(73)
    assert not search.closed_recently(2)  # the drive's start: another place, still open
    search.loop_accepted(160, 2)
    assert search.closed_recently(0) and not search.closed_recently(69)  # only the newest source's loops


def test_each_earlier_pass_gets_a_candidate_before_the_closest_pass_gets_more():
    # A place driven through twice before (ids 0-9 along x, ids 40-49 on a lane 6 m over), now a third time.
    x = np.r_[np.arange(10.0), np.zeros(30), np.arange(10.0), np.zeros(10), [4.5]]
    y = np.r_[np.zeros(10), np.full(30, 500.0), np.full(10, 6.0), np.full(10, 900.0), [1.0]]
    positions = np.stack([x, y, np.zeros(len(x))], axis=1)
    stamps, travelled = np.arange(len(x), dtype=float), np.arange(len(x)) * 10.0
    search = CandidateSearch(LoopConfig(search_radius=10.0, min_travel=20.0, min_time_gap=5.0, max_candidates=3))
    candidates = search.find(len(x) - 1, positions, stamps, travelled, np.ones(len(x), dtype=bool))
    # the closest of the first pass (4 or 5), the closest of the second (44 or 45), then the next closest
    assert [c.target_id for c in candidates] == [4, 44, 5]
    assert candidates[0].distance < candidates[1].distance


def test_a_revisit_beyond_the_old_radius_is_proposed_right_after_a_loop():
    # Issue 26: a pass 35 m aside (10-12 % overlap, which PREDATOR registers) right after a loop had re-anchored the
    # estimate, so the radius had not grown for drift: the default 25 m radius proposes nothing, 40 m does.
    positions, stamps, travelled = _out_and_back(count=120, step=1.5)
    positions[60:, 1] = 35.0
    verifiable = np.ones(len(positions), dtype=bool)
    query = 100  # above keyframe 19 of the first pass, 35 m aside, 121 m back along the path
    for radius, found in ((LoopConfig().search_radius, False), (40.0, True)):
        config = LoopConfig(search_radius=radius)
        search = CandidateSearch(config)
        search.loop_accepted(query - config.min_interval, 40)  # a loop just before: not suppressed, 3 m since
        assert not search.suppressed(query) and search.radii(query, travelled)[19] < radius + 0.5
        targets = [c.target_id for c in search.find(query, positions, stamps, travelled, verifiable)]
        assert (targets[:1] == [19]) is found, (radius, targets)


def test_a_revisit_adds_loops_spread_along_it_every_min_interval_keyframes():
    # Out along a street (lane y = -2) and back the other way (y = +2), odometry taken as it is, loops verified by
    # ICP from the prior as they come: the return pass gets a loop every min_interval keyframes, not one.
    world = street_scene(seed=3)
    xs = np.arange(-40.0, 41.0, 2.0)
    truth = [from_xyz_rpy(x, -2.0, 1.7, 0, 0, 0.0) for x in xs] + [
        from_xyz_rpy(x, 2.0, 1.7, 0, 0, np.pi) for x in xs[::-1]
    ]
    config = with_updates(
        MappingConfig(),
        {
            "keyframe.distance": 1.9,
            "keyframe.voxel_size": 0.4,
            "loop.place_recognition": "none",
            "loop.min_interval": 2,  # a loop every other keyframe (the default, 5, spreads them wider)
            "pose_graph.odometry_edges": "odometry",
            "acceptance.min_inliers": 0,  # ICP reports no feature inliers
            "acceptance.min_inlier_ratio": 0.0,
            "acceptance.min_fitness": 0.5,
            "acceptance.max_rmse": 0.2,
        },
    )
    icp = IcpPointToPlane()
    pipeline = LoopClosurePipeline(
        config, lambda source, target, init: icp.register(source.points, target.points, init)
    )
    loops = []
    for i, T in enumerate(truth):
        pipeline.process_scan(i * 0.2, scan(world, T, 30.0, seed=i), T)
        loops += [event for event in pipeline.verify_pending() if event.accepted]
    interval = config.loop.min_interval
    sources = sorted(event.source_id for event in loops)
    gaps = np.diff(sources)
    # bounded: one loop per min_interval keyframes at most (the verifier is not flooded) ...
    pairs = sorted((event.source_id, event.target_id) for event in loops)
    assert len(loops) == len(set(sources)) and gaps.min() >= interval, pairs
    # ... and spread along the whole revisit: no stretch of it left without a loop, over 25 m of the pass
    assert gaps.max() <= interval + 1 and sources[-1] - sources[0] >= 12 and len(loops) >= 10, pairs
    stamps = pipeline.keyframes.stamps
    for event in loops:
        source, target = (truth[int(round(stamps[i] / 0.2))] for i in (event.source_id, event.target_id))
        error = invert(invert(target) @ source) @ event.T_target_source
        assert np.linalg.norm(error[:3, 3]) < 0.2 and rotation_angle_deg(error[:3, :3]) < 1.0
