"""Inputs a hostile but fair user can send never stop the scan path: degenerate and huge clouds are refused
or thinned with a reason before odometry, stamps that go backwards or repeat are refused, duplicate
PointCloud2 fields are malformed, and damaged weights give one line without unsafe advice."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from registration_scene import scan, street_scene

from predator_ros.geometry.transforms import from_xyz_rpy, invert
from predator_ros.mapping import LoopClosurePipeline, MappingConfig, with_updates
from predator_ros.mapping.config import ScanConfig
from predator_ros.mapping.scan_checks import checked_points
from predator_ros.messages.decode import ConversionError, pointcloud2_to_array
from predator_ros.model import CheckpointError, load_checkpoint
from predator_ros.ros.conversions import array_to_pointcloud2

REPO = Path(__file__).resolve().parents[1]
NO_LOOPS = {"pose_graph.enabled": False, "loop.min_travel": 1e6}


def never_verified(source, target, init):
    raise AssertionError("no loop candidate is expected here")


def kiss_pipeline() -> LoopClosurePipeline:
    config = with_updates(
        MappingConfig(),
        {
            **NO_LOOPS,
            "odometry.source": "kiss_icp",
            "odometry.kiss_icp_max_range": 30.0,
            "odometry.kiss_icp_voxel_size": 0.5,
        },
    )
    return LoopClosurePipeline(config, never_verified)


def test_degenerate_clouds_are_refused_with_a_reason_before_odometry():
    pipeline = kiss_pipeline()
    rng = np.random.default_rng(0)
    absurd = rng.uniform(-1, 1, (3000, 3)) * 1e38
    cases = [
        ("empty_scan", absurd),
        ("too_few_points", np.array([[1.0, 2.0, 3.0]])),
        ("degenerate_extent", np.tile([[4.0, 5.0, 6.0]], (5000, 1))),
        ("empty_scan", np.full((100, 3), np.inf)),
    ]
    for i, (reason, points) in enumerate(cases):
        assert pipeline.process_scan(float(i), points).dropped == [(float(i), reason)]
    assert pipeline.stats.dropped == {"empty_scan": 2, "too_few_points": 1, "degenerate_extent": 1}
    assert pipeline.odometry.kiss_icp.last_pose is None  # KISS-ICP never saw one of them


def test_absurd_points_are_dropped_and_big_clouds_thinned_to_the_budget():
    config = ScanConfig(max_points=1000, max_range=100.0)
    points = np.random.default_rng(1).uniform(-50, 50, (4500, 3))
    points[:7] = [1e38, 0.0, 0.0]
    kept, problem = checked_points(points, config)
    assert problem == "" and 500 < len(kept) <= 1000 and np.abs(kept).max() <= 50.0  # every 5th of 4493


def test_a_random_cloud_between_real_scans_is_refused_and_odometry_goes_on():
    world, pipeline = street_scene(seed=3), kiss_pipeline()
    truth = [from_xyz_rpy(-10 + 0.8 * i, 0.0, 1.7, 0.0, 0.0, 0.0) for i in range(12)]
    for i in range(6):
        pipeline.process_scan(0.1 * i, scan(world, truth[i], 30.0, seed=i))
    cube = np.random.default_rng(2).uniform(-25, 25, (600_000, 3))  # thinned to 300k, then fits nowhere
    assert pipeline.process_scan(0.65, cube).dropped == [(0.65, "odometry_no_fit")]
    for i in range(6, 12):
        pipeline.process_scan(0.1 * i, scan(world, truth[i], 30.0, seed=i))
    T_odom_base = pipeline.odometry.kiss_icp.last_pose
    assert np.linalg.norm(T_odom_base[:3, 3] - (invert(truth[0]) @ truth[-1])[:3, 3]) < 0.1


def test_stamps_that_go_backwards_or_repeat_are_refused_and_counted():
    pipeline = LoopClosurePipeline(with_updates(MappingConfig(), NO_LOOPS), never_verified)
    points = np.random.default_rng(3).uniform(-20, 20, (2000, 3))
    for stamp, x in ((1.0, 0.0), (2.0, 2.0), (2.0, 4.0), (1.5, 6.0), (3.0, 8.0), (float("nan"), 10.0)):
        pipeline.process_scan(stamp, points, from_xyz_rpy(x, 0, 0, 0, 0, 0))
    assert pipeline.keyframes.stamps.tolist() == [1.0, 2.0, 3.0]
    assert pipeline.stats.dropped == {"stamp_not_increasing": 2, "bad_stamp": 1}


def posed_scans(pipeline, stamps, points, x0: float = 0.0) -> list:
    """Feed a scan at each stamp, 2 m apart (each a keyframe when taken); the events of each."""
    return [
        pipeline.process_scan(float(stamp), points, from_xyz_rpy(x0 + 2.0 * i, 0, 0, 0, 0, 0))
        for i, stamp in enumerate(stamps)
    ]


def test_one_far_future_stamp_costs_one_scan_and_mapping_goes_on():
    pipeline = LoopClosurePipeline(with_updates(MappingConfig(), NO_LOOPS), never_verified)
    points = np.random.default_rng(3).uniform(-20, 20, (2000, 3))
    events = posed_scans(pipeline, [100, 101, 102, 2_000_000_000, 103, 104, 105, 106, 107], points)
    assert events[3].dropped == [(2e9, "stamp_jump")]
    assert pipeline.keyframes.stamps.tolist() == [100, 101, 102, 103, 104, 105, 106, 107]
    assert pipeline.stats.counts["timeline_restarts"] == 0 and pipeline.session_starts == [0]


def test_a_stream_that_moved_to_another_timeline_is_taken_as_a_new_session():
    """The first scan carries a wild stamp (nothing before it to compare with), or the clock jumps back for good:
    after scan.timeline_restart agreeing stamps the new timeline is taken, in a new session."""
    pipeline = LoopClosurePipeline(with_updates(MappingConfig(), NO_LOOPS), never_verified)
    points = np.random.default_rng(4).uniform(-20, 20, (2000, 3))
    restart = pipeline.config.scan.timeline_restart
    events = posed_scans(pipeline, [2_000_000_000, *range(103, 103 + restart + 2)], points)
    assert [e.dropped for e in events[1:restart]] == [[(103.0 + i, "stamp_not_increasing")] for i in range(restart - 1)]
    assert events[restart].timeline_restart == (2e9, 103.0 + restart - 1, 1)
    assert pipeline.keyframes.stamps.tolist() == [2e9, *(103.0 + i for i in range(restart - 1, restart + 2))]
    assert pipeline.session_starts == [0, 1] and pipeline.stats.counts["timeline_restarts"] == 1
    # Stamps that disagree among themselves (a random mess) never make a timeline
    mess = posed_scans(pipeline, [50, 10, 5e8, 20, 1e5, 30, 9, 1e9, 1], points, x0=100.0)
    assert all(e.dropped and e.timeline_restart is None for e in mess)


def test_one_far_future_odometry_stamp_does_not_empty_the_odometry_history():
    config = with_updates(MappingConfig(), {**NO_LOOPS, "odometry.source": "topic"})
    pipeline = LoopClosurePipeline(config, never_verified)
    points = np.random.default_rng(5).uniform(-20, 20, (2000, 3))
    pipeline.add_odometry(100.0, np.eye(4))
    pipeline.add_odometry(2e9, np.eye(4))  # would have forgotten everything odometry.history before it
    for i in range(1, 6):
        pipeline.add_odometry(100.0 + 0.1 * i, from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0))
        pipeline.process_scan(100.0 + 0.1 * i - 0.05, points)
    assert pipeline.stats.dropped == {"odometry_stamp_jump": 1}
    assert len(pipeline.keyframes.stamps) == 5


def test_little_endian_data_marked_big_endian_decodes_without_numpy_warnings():
    cloud = array_to_pointcloud2(np.random.default_rng(1).uniform(-20, 20, (3000, 3)))
    cloud.is_bigendian = True  # garbage floats, NaN among them: their cast used to warn on stderr
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        values = pointcloud2_to_array(cloud)
    assert np.isfinite(values).all() and 0 < len(values) < 3000


def test_duplicate_pointfield_names_are_malformed():
    cloud = array_to_pointcloud2(np.array([[1.0, 2.0, 3.0]]))
    cloud.fields = [*cloud.fields, type(cloud.fields[0])(name="x", offset=8, datatype=7, count=1)]
    with pytest.raises(ConversionError, match="duplicate field names"):
        pointcloud2_to_array(cloud)


class _Touches:
    """A pickle that would create a file if it were ever unpickled with code execution."""

    def __init__(self, path: Path):
        self.path = path

    def __reduce__(self):
        return open, (str(self.path), "w")


@pytest.mark.parametrize("content", ["empty", "pickle", "truncated"])
def test_damaged_weights_give_one_line_naming_the_file(tmp_path, content):
    path, sentinel = tmp_path / f"{content}.pt", tmp_path / "code_ran"
    shipped = (REPO / "predator_ros" / "weights" / "predator_cpu_lean.pt").read_bytes()
    path.write_bytes(
        {"empty": b"", "pickle": pickle.dumps(_Touches(sentinel)), "truncated": shipped[: len(shipped) // 3]}[content]
    )
    with pytest.raises(CheckpointError) as error:
        load_checkpoint(path)
    text = str(error.value)
    assert str(path) in text and "\n" not in text and len(text) < 400, text
    assert text.split(str(path), 1)[1].strip(" :"), "the reason is empty"
    assert "weights_only" not in text.replace("weights_only=True", "") and "False" not in text, text
    assert not sentinel.exists()


def test_the_node_refuses_damaged_weights_with_one_line(tmp_path):
    weights = tmp_path / "broken.pt"
    weights.write_bytes(pickle.dumps({"not": "a checkpoint"}, protocol=4))
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "predator_ros.ros.registrar_node",
            "--ros-args",
            "-p",
            f"verification.weights:={weights}",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = (result.stdout + result.stderr).strip().splitlines()
    assert result.returncode != 0 and len(lines) == 1, lines
    assert lines[0].startswith("registrar: ") and str(weights) in lines[0] and "weights_only" not in lines[0]
