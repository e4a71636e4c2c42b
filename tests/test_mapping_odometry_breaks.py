"""When KISS-ICP loses its track (scans missing before it, e.g. shed by a node that fell behind, or a step no
vehicle makes), the pipeline says so (odometry_breaks in the stats, a log note) and starts a new odometry
segment: no edge joins the keyframes across the break. A drive without gaps reports none."""

import numpy as np
from registration_scene import scan, street_scene

from predator_ros.geometry.transforms import from_xyz_rpy
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.mapping.config import OdometryConfig
from predator_ros.mapping.odometry import OdometryWatch
from predator_ros.mapping.scan_intake import InputBook, ScanBacklog

PERIOD, STEP, RANGE = 0.1, 0.5, 30.0  # 5 m/s at 10 Hz
CONFIG = with_updates(
    MappingConfig(),
    {
        "odometry.source": "kiss_icp",
        "odometry.kiss_icp_voxel_size": 0.5,
        "odometry.kiss_icp_max_range": RANGE,
        "keyframe.distance": 1.9,
        "keyframe.backlog_widening": 0.0,
        "keyframe.voxel_size": 0.4,
    },
)


def _drive(count: int):
    """(stamp, scan) at 10 Hz along a straight street, 0.5 m apart."""
    world = street_scene(seed=3)
    for i in range(count):
        yield PERIOD * i, scan(world, from_xyz_rpy(-12 + STEP * i, 0, 1.7, 0, 0, 0), RANGE, seed=i)


def _edges(pipeline: LoopClosurePipeline) -> list[bool]:
    """Per keyframe, whether the pose graph holds an odometry edge from the one before."""
    return [pipeline.pose_graph.edge(i) is not None for i in range(pipeline.keyframes.next_id)]


def test_a_drive_without_gaps_reports_no_break():
    pipeline = LoopClosurePipeline(CONFIG, verifier=None)
    for stamp, points in _drive(40):
        assert not pipeline.process_scan(stamp, points).odometry_breaks
    assert pipeline.stats.as_dict()["odometry_breaks"] == {}
    assert pipeline.session_starts == [0]
    assert _edges(pipeline) == [False] + [True] * (pipeline.keyframes.next_id - 1)


def test_clouds_shed_before_the_odometry_are_a_reported_break_with_no_edge_across():
    # The node's scan thread stalls for a second: its backlog of 2 sheds the clouds KISS-ICP needed. KISS-ICP in
    # its child process, as in the node: the restart goes down the pipe too.
    pipeline = LoopClosurePipeline(with_updates(CONFIG, {"odometry.kiss_icp_process": True}), verifier=None)
    book = InputBook(ScanBacklog(size=2, max_bytes=2**30), ScanBacklog(size=2, max_bytes=2**30))
    events = []
    try:
        for i, (stamp, points) in enumerate(_drive(45)):
            book.backlog.put((stamp, points))
            if not 15 <= i < 25:  # the thread is back: it takes the 2 newest (24, 25), in order
                while (item := book.backlog.get(timeout=0.0)) is not None:
                    events.append(pipeline.process_scan(*item))
    finally:
        pipeline.odometry.close()
    assert book.backlog.shed == 9  # scans 15-23: KISS-ICP goes from scan 14 to scan 24
    breaks = [b for e in events for b in e.odometry_breaks]
    assert len(breaks) == 1 and breaks[0][1:] == ("scan_gap", 1)
    assert pipeline.stats.as_dict()["odometry_breaks"] == {"scan_gap": 1}
    # The broken step is no edge: the scan after the gap starts session 1, its first keyframe has no edge.
    first = pipeline.session_starts[1]
    assert pipeline.keyframes.stamps[first] == breaks[0][0]
    assert _edges(pipeline) == [i not in (0, first) for i in range(pipeline.keyframes.next_id)]
    # KISS-ICP goes on afresh from the guess: the drive still moves on at 0.5 m per scan after the break.
    stamps, poses = pipeline.keyframes.stamps, pipeline.keyframes.poses
    after = np.flatnonzero(stamps > breaks[0][0])
    assert len(after) >= 2
    step = np.linalg.norm(poses[after[-1]][:3, 3] - poses[after[0]][:3, 3])
    assert abs(step - STEP / PERIOD * (stamps[after[-1]] - stamps[after[0]])) < 0.2
    # And the node logs it, throttled, with the clouds shed.
    notes = [n for e in events for n in book.notes(e, pipeline.stats.dropped, CONFIG, pipeline.stats.odometry_breaks)]
    logged = [message for how, key, message in notes if key == "odometry_break"]
    assert len(logged) == 1 and "scan_gap" in logged[0] and "shed 9 clouds" in logged[0]


def test_the_watch_tells_gaps_and_implausible_steps_from_a_drive():
    watch = OdometryWatch(OdometryConfig())
    for i in range(10):  # 10 Hz, 10 m/s, with one scan missing: no break
        stamp = PERIOD * (i + (i >= 5))
        pose = from_xyz_rpy(10.0 * stamp, 0, 0, 0, 0, 0)
        assert watch.check(stamp, pose) == ("", pose)
    stamp += 4 * PERIOD  # 3 scans missing: more than 3.5 periods
    reason, guess = watch.check(stamp, from_xyz_rpy(10.0 * stamp, 0, 0, 0, 0, 0))
    assert reason == "scan_gap" and guess[0, 3] == 10.0 * stamp
    watch.restart(stamp, guess)
    jumped = guess @ from_xyz_rpy(8.0, 0, 0, 0, 0, 0)  # 80 m/s
    reason, guess_after_jump = watch.check(stamp + PERIOD, jumped)
    assert reason == "implausible_speed" and np.allclose(guess_after_jump, guess)  # the pose before the jump
    watch.restart(stamp + PERIOD, guess)
    turned = guess @ from_xyz_rpy(1.0, 0, 0, 0, 0, np.radians(60.0))  # 600 deg/s
    assert watch.check(stamp + 2 * PERIOD, turned)[0] == "implausible_turn"


def _mapped(split: bool, map_every: int = 1):
    """The drive with scans 20-24 missing (a break), mapped at once or, as in the node, on a mapping backlog of 2
    worked off after every `map_every` scans: (pipeline, its events, the backlog)."""
    pipeline = LoopClosurePipeline(CONFIG, verifier=None)
    backlog = ScanBacklog(size=2, max_bytes=2**30)
    if split:
        pipeline.map_on_own_thread(backlog)
    events = []
    for i, (stamp, points) in enumerate(_drive(40)):
        if 20 <= i < 25:
            continue
        events.append(pipeline.process_scan(stamp, points))
        while split and i % map_every == 0 and (mapped := pipeline.map_next(timeout=0.0)) is not None:
            events.append(mapped)
    while split and (mapped := pipeline.map_next(timeout=0.0)) is not None:
        events.append(mapped)
    return pipeline, events, backlog


def test_mapping_on_its_own_thread_maps_as_mapping_at_once_and_sheds_only_the_mapping():
    at_once, at_once_events, _ = _mapped(split=False)
    split, split_events, backlog = _mapped(split=True)
    assert backlog.shed == 0
    assert np.array_equal(split.keyframes.stamps, at_once.keyframes.stamps)
    assert split.session_starts == at_once.session_starts == [0, split.session_starts[1]]
    assert _edges(split) == _edges(at_once)
    assert [b for e in split_events for b in e.odometry_breaks] == [
        b for e in at_once_events for b in e.odometry_breaks
    ]
    # Mapping far behind (worked off every 8th scan): scans lose their keyframes, shed from the mapping backlog, but
    # the break's session start is never shed, and every scan had odometry (KISS-ICP kept its track: no second break).
    behind, behind_events, backlog = _mapped(split=True, map_every=8)
    assert backlog.shed > 0 and behind.keyframes.next_id < at_once.keyframes.next_id
    assert len(behind.session_starts) == 2
    assert behind.stats.as_dict()["odometry_breaks"] == {"scan_gap": 1}
    stamps, poses = behind.keyframes.stamps, behind.keyframes.poses
    after = np.flatnonzero(stamps >= stamps[behind.session_starts[1]])
    travelled = np.linalg.norm(poses[after[-1]][:3, 3] - poses[after[0]][:3, 3])
    assert len(after) >= 2 and abs(travelled - STEP / PERIOD * (stamps[after[-1]] - stamps[after[0]])) < 0.2
