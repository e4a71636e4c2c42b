"""Overlap ratio, the KITTI 10 m protocol, loop mining, bucketing, ICP refinement and pair files."""

import json

import numpy as np
import pytest

from predator_ros.data import plot_pair_overlaps
from predator_ros.data.kitti import write_sequence
from predator_ros.data.pair_io import load_pairs, save_pairs
from predator_ros.data.pair_mining import PairMiningConfig, bucket_counts, mine_pairs
from predator_ros.data.pairs import (
    ScanPair,
    VoxelizedScans,
    kitti_pairs,
    label_pairs,
    loop_pairs,
    mutual_overlap,
    overlap_bucket,
    overlap_ratio,
    refine_ground_truth,
    relative_transform,
)
from predator_ros.geometry.metrics import relative_rotation_error_deg
from predator_ros.geometry.transforms import from_xyz_rpy, invert, make_transform, transform_points


def _patch(x0, y0, size_x, size_y, spacing=0.05):
    """A dense horizontal square grid of points at z = 0.1 (every 0.3 m voxel is occupied)."""
    xs = np.arange(x0 + spacing / 2, x0 + size_x, spacing)
    ys = np.arange(y0 + spacing / 2, y0 + size_y, spacing)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.1)])


def _box_surfaces(rng, center, size, yaw, density=12.0):
    """Points sampled uniformly on the four walls and the roof of a yawed box standing on z = 0."""
    sx, sy, sz = size
    faces = [
        ((sx, sz), lambda u, v: np.column_stack([u - sx / 2, np.full_like(u, -sy / 2), v])),
        ((sx, sz), lambda u, v: np.column_stack([u - sx / 2, np.full_like(u, sy / 2), v])),
        ((sy, sz), lambda u, v: np.column_stack([np.full_like(u, -sx / 2), u - sy / 2, v])),
        ((sy, sz), lambda u, v: np.column_stack([np.full_like(u, sx / 2), u - sy / 2, v])),
        ((sx, sy), lambda u, v: np.column_stack([u - sx / 2, v - sy / 2, np.full_like(u, sz)])),
    ]
    points = []
    for (a, b), face in faces:
        n = int(a * b * density)
        points.append(face(rng.uniform(0, a, n), rng.uniform(0, b, n)))
    return transform_points(from_xyz_rpy(*center, 0, 0, yaw), np.concatenate(points))


def _town(seed):
    """A ground plane with boxes of varied size and heading: constrains all six DoF of ICP."""
    rng = np.random.default_rng(seed)
    ground = np.column_stack([rng.uniform(-40, 40, 40000), rng.uniform(-40, 40, 40000), np.zeros(40000)])
    layout = np.random.default_rng(0)  # the same buildings for every sampling seed
    boxes = [
        _box_surfaces(rng, (*layout.uniform(-35, 35, 2), 0.0), layout.uniform(2, 9, 3), layout.uniform(-np.pi, np.pi))
        for _ in range(30)
    ]
    return np.concatenate([ground, *boxes])


def _scan(world_points, T_world_sensor, max_range=25.0):
    local = transform_points(invert(T_world_sensor), world_points)
    return local[np.linalg.norm(local[:, :2], axis=1) < max_range]


def test_overlap_ratio_of_patches_with_known_shared_part():
    shared = _patch(0, 0, 3.0, 3.0)  # 10 x 10 voxels of 0.3 m
    source_only = _patch(0, 6.0, 3.0, 9.0)  # 10 x 30 voxels, > 2 m from any target point
    target_only = _patch(9.0, 0, 3.0, 3.0)  # 10 x 10 voxels
    source, target = np.concatenate([shared, source_only]), np.concatenate([shared, target_only])
    assert overlap_ratio(source, target, np.eye(4)) == pytest.approx(100 / 400)
    assert mutual_overlap(source, target, np.eye(4)) == pytest.approx((0.25, 0.5))
    # Express the source in its own rotated frame: the ratio must not depend on the frames.
    T_target_source = from_xyz_rpy(4.0, -2.0, 0.5, 0.0, 0.0, 0.7)
    source_in_own_frame = transform_points(invert(T_target_source), source)
    assert overlap_ratio(source_in_own_frame, target, T_target_source) == pytest.approx(0.25, abs=0.03)
    assert overlap_ratio(source_in_own_frame, target, np.eye(4)) < 0.05  # wrong transform: no overlap
    # A tolerance below the sampling gap between the clouds finds less overlap.
    assert overlap_ratio(source_in_own_frame, target, T_target_source, tolerance=0.05) < 0.2


def test_buckets_follow_the_paper_regimes():
    assert [overlap_bucket(v) for v in (0.0, 0.099, 0.1, 0.29, 0.3, 0.59, 0.6, 1.0)] == [
        "<10",
        "<10",
        "10-30",
        "10-30",
        "30-60",
        "30-60",
        ">60",
        ">60",
    ]
    with pytest.raises(ValueError):
        overlap_bucket(float("nan"))


def _line_poses(xs, y=0.0, yaw=0.0):
    return np.stack([from_xyz_rpy(x, y, 0, 0, 0, yaw) for x in xs])


def test_kitti_protocol_pairs_first_scan_ten_metres_on():
    poses = _line_poses(np.arange(41, dtype=float))  # 1 m per scan
    pairs = kitti_pairs(poses)
    assert [(p.source, p.target) for p in pairs] == [(0, 10), (11, 21), (22, 32)]
    np.testing.assert_allclose(pairs[0].T_target_source[:3, 3], [-10.0, 0.0, 0.0])
    assert all(p.kind == "kitti10m" and p.bucket == "" for p in pairs)
    dense = kitti_pairs(poses, stride=5)
    assert [(p.source, p.target) for p in dense][:3] == [(0, 10), (5, 15), (10, 20)]
    assert len(dense) == 7  # sources 0..30
    # Irregular spacing with a stop: the partner is the first scan at >= 10 m, never an earlier one.
    xs = np.array([0.0, 4.0, 9.9, 9.9, 9.9, 10.0, 13.0, 25.0])
    assert [(p.source, p.target) for p in kitti_pairs(_line_poses(xs))] == [(0, 5), (6, 7)]
    # A short look-ahead skips scans whose partner is too many scans away.
    assert [(p.source, p.target) for p in kitti_pairs(_line_poses(xs), max_lookahead=3)] == [(4, 7)]


def test_loop_pairs_find_the_opposite_direction_return_only():
    out = _line_poses(np.arange(0.0, 101.0), y=0.0)
    back = _line_poses(np.arange(100.0, -1.0, -1.0), y=3.0, yaw=np.pi)  # 3 m lateral offset
    poses = np.concatenate([out, back])
    times = np.arange(len(poses), dtype=float)
    pairs = loop_pairs(poses, times, radius=5.0, min_time_gap=30.0, min_travel=50.0, max_per_scan=1)
    assert pairs, "the return leg must be paired with the outbound leg"
    for p in pairs:
        assert p.kind == "loop" and p.source > p.target
        assert times[p.source] - times[p.target] >= 30.0
        assert np.linalg.norm(poses[p.source, :3, 3] - poses[p.target, :3, 3]) <= 5.0
        np.testing.assert_allclose(p.T_target_source, relative_transform(poses, p.source, p.target))
    sources = [p.source for p in pairs]
    assert len(sources) == len(set(sources))  # max_per_scan = 1
    # Brute force: every later scan with an eligible earlier scan gets its nearest one.
    travelled = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1))])

    def eligible(j):
        """(distance, index) of the earlier scans that make a loop with scan j."""
        distance = np.linalg.norm(poses[:j, :3, 3] - poses[j, :3, 3], axis=1)
        ok = (times[j] - times[:j] >= 30) & (travelled[j] - travelled[:j] >= 50) & (distance <= 5.0)
        return sorted(zip(distance[ok], np.flatnonzero(ok)))

    expected = {j: eligible(j)[0][1] for j in range(len(poses)) if eligible(j)}
    assert {p.source: p.target for p in pairs} == expected
    # Several partners per scan spread from the nearest to the farthest candidate.
    spread = loop_pairs(poses, times, radius=5.0, max_per_scan=2)
    assert len(spread) > len(pairs)
    for j in expected:
        partners = sorted(p.target for p in spread if p.source == j)
        assert partners == sorted({eligible(j)[0][1], eligible(j)[-1][1]})
    assert loop_pairs(poses, times, radius=2.0) == []  # the lanes are 3 m apart
    with pytest.raises(ValueError):
        loop_pairs(poses, times[:-1])


def test_icp_refinement_recovers_perturbed_ground_truth():
    T_world_a, T_world_b = from_xyz_rpy(0, 0, 1.7, 0, 0, 0.1), from_xyz_rpy(6, 2, 1.7, 0.01, -0.01, 0.5)
    source = _scan(_town(1), T_world_a)
    target = _scan(_town(2), T_world_b)  # independent sampling of the same scene
    T_gt = invert(T_world_b) @ T_world_a
    T_noisy = from_xyz_rpy(0.3, -0.25, 0.1, 0.01, -0.01, np.radians(2.0)) @ T_gt
    scans = VoxelizedScans(lambda i: (source, target)[i], voxel_size=0.3)
    for method in ("point_to_plane", "point_to_point"):
        T = refine_ground_truth(scans.points(0), scans.points(1), T_noisy, method=method)
        assert np.linalg.norm(T[:3, 3] - T_gt[:3, 3]) < 0.05, method
        assert relative_rotation_error_deg(T, T_gt) < 0.2, method
    far_away = target + 500.0
    with pytest.warns(RuntimeWarning, match="keeping the initial"):
        T_kept = refine_ground_truth(scans.points(0), far_away, T_noisy)
    np.testing.assert_array_equal(T_kept, T_noisy)
    with pytest.raises(ValueError):
        refine_ground_truth(source, target, T_noisy, method="gicp")


def test_label_pairs_attaches_overlap_and_drops_low_overlap():
    world = _town(3)
    poses = _line_poses(np.arange(0.0, 60.0, 2.0), y=0.0)
    poses[:, 2, 3] = 1.7
    scans = VoxelizedScans(lambda i: _scan(world, poses[i]), voxel_size=0.3, cache_size=64)
    candidates = kitti_pairs(poses, stride=1, min_distance=10.0) + [
        ScanPair(0, 29, relative_transform(poses, 0, 29), kind="loop")
    ]  # 58 m apart: no overlap
    kept = label_pairs(candidates, scans, progress=False)
    everything = label_pairs(candidates, scans, min_overlap=None, progress=False)
    assert len(everything) == len(candidates) and len(kept) < len(everything)
    assert everything[-1].bucket == "<10" and all(p.overlap >= 0.1 for p in kept)
    direct = overlap_ratio(_scan(world, poses[0]), _scan(world, poses[5]), relative_transform(poses, 0, 5))
    assert everything[0].overlap == pytest.approx(direct)
    assert all(p.bucket == overlap_bucket(p.overlap) for p in everything)
    refined = label_pairs(candidates[:2], scans, refine=True, progress=False)
    assert relative_rotation_error_deg(refined[0].T_target_source, candidates[0].T_target_source) < 0.2


def test_pair_files_round_trip_and_reject_garbage(tmp_path):
    pairs = [
        ScanPair(3, 17, from_xyz_rpy(1.25, -3.5, 0.1, 0.01, 0.02, 2.9), 0.4321, "kitti10m", "30-60"),
        ScanPair(250, 12, from_xyz_rpy(-2, 1, 0, 0, 0, np.pi), 0.15, "loop", "10-30"),
        ScanPair(1, 2, make_transform(), float("nan"), "kitti10m", ""),
    ]
    for name in ("pairs.csv", "sub/pairs.json"):
        save_pairs(tmp_path / name, pairs)
        loaded = load_pairs(tmp_path / name)
        assert len(loaded) == 3
        for a, b in zip(pairs, loaded):
            assert (a.source, a.target, a.kind, a.bucket) == (b.source, b.target, b.kind, b.bucket)
            np.testing.assert_array_equal(a.T_target_source, b.T_target_source)
            assert a.overlap == b.overlap or (np.isnan(a.overlap) and np.isnan(b.overlap))
    bad_csv = tmp_path / "bad.csv"
    bad_csv.write_text((tmp_path / "pairs.csv").read_text().replace("kitti10m", "kitti5m", 1))
    with pytest.raises(ValueError, match="bad.csv:2"):
        load_pairs(bad_csv)
    truncated = tmp_path / "truncated.json"
    truncated.write_text((tmp_path / "sub/pairs.json").read_text()[:-40])
    with pytest.raises(ValueError, match="not valid JSON"):
        load_pairs(truncated)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"pairs": []}))
    with pytest.raises(ValueError, match="not a predator_ros pair list"):
        load_pairs(other)
    with pytest.raises(ValueError):
        save_pairs(tmp_path / "pairs.txt", pairs)
    with pytest.raises(FileNotFoundError):
        load_pairs(tmp_path / "missing.csv")


def test_mine_pairs_labels_both_kinds_from_a_config(tmp_path):
    world = _town(4)
    out = _line_poses(np.arange(-30.0, 31.0, 2.0), y=0.0)
    back = _line_poses(np.arange(30.0, -31.0, -2.0), y=4.0, yaw=np.pi)
    poses = np.concatenate([out, back])
    poses[:, 2, 3] = 1.7
    times = np.arange(len(poses), dtype=float)
    (tmp_path / "pairs.yaml").write_text("loop_radius: 6.0\nloop_min_travel: 40.0\nmin_overlap: null\n")
    config = PairMiningConfig.from_yaml(tmp_path / "pairs.yaml")
    assert config.loop_radius == 6.0 and config.min_overlap is None
    pairs = mine_pairs(poses, times, lambda i: _scan(world, poses[i]), config, progress=False)
    counts = bucket_counts(pairs)
    assert set(counts) == {"kitti10m", "loop"}
    assert sum(counts["kitti10m"].values()) == len(kitti_pairs(poses))
    loops = [p for p in pairs if p.kind == "loop"]
    assert sum(counts["loop"].values()) == len(loops) > 0
    # Opposite direction 4 m apart within a 25 m range: the revisits overlap substantially.
    assert np.median([p.overlap for p in loops]) > 0.3
    with pytest.raises(ValueError, match="unknown key loop_raduis"):
        PairMiningConfig.from_dict({"loop_raduis": 5.0})
    with pytest.raises(ValueError):
        PairMiningConfig(voxel_size=0.0)


def test_overlap_histogram_script_writes_png_and_table(tmp_path, capsys):
    world = _town(5)
    poses = _line_poses(np.arange(-20.0, 21.0, 2.0))
    poses[:, 2, 3] = 1.7
    scans = [np.column_stack([s, np.full(len(s), 0.5)]) for s in (_scan(world, p) for p in poses)]
    write_sequence(tmp_path / "kitti", "03", scans, poses, np.arange(len(poses)) * 0.1, np.eye(4))
    module = plot_pair_overlaps
    png, csv_path = tmp_path / "hist.png", tmp_path / "pairs.csv"
    assert (
        module.main([str(tmp_path / "kitti"), "03", str(png), "--kitti-stride", "1", "--pairs-out", str(csv_path)]) == 0
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = capsys.readouterr().out
    assert "| kitti10m |" in table
    assert len(load_pairs(csv_path)) == len(kitti_pairs(poses, stride=1))  # min_overlap off: all kept
    assert module.main([str(tmp_path / "missing"), "03", str(png)]) == 2
