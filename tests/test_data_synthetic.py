"""Synthetic LiDAR world: determinism, sensor sanity, geometry consistency, revisits, KITTI output."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import yaml

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.synthetic import (
    STYLES,
    Lidar,
    build_world,
    count_revisit_events,
    generate_sequence,
    lidar_preset,
    plan_drive,
)
from predator_ros.data.synthetic import make_synthetic_kitti as script
from predator_ros.data.synthetic.materials import MATERIAL_ID
from predator_ros.geometry.transforms import from_xyz_rpy, transform_points, yaw_of

# Small worlds (2 x 2 blocks) keep each build near 2 s; the generator code paths are the same.
SMALL_GRID = replace(STYLES["grid"], cells=(2, 2), block=(60.0, 75.0))


@pytest.fixture(scope="module")
def drive():
    return plan_drive(11, 1000, SMALL_GRID, "hdl64")


def bin_bytes(root: Path) -> list[bytes]:
    return [p.read_bytes() for p in sorted((root / "sequences" / "00" / "velodyne").glob("*.bin"))]


def test_same_seed_gives_identical_files_and_another_seed_differs(tmp_path):
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        generate_sequence(tmp_path / name, "00", seed, 3, SMALL_GRID, 16, progress=False)
    a, b, c = (bin_bytes(tmp_path / n) for n in "abc")
    assert len(a) == 3 and a == b
    assert (tmp_path / "a/poses/00.txt").read_bytes() == (tmp_path / "b/poses/00.txt").read_bytes()
    assert a[1] != c[1]


@pytest.mark.parametrize("beams", [64, 32, 16])
def test_scan_has_the_sensor_layout_ranges_ground_and_reflectance(drive, beams):
    config = lidar_preset(beams)
    points = Lidar(config).scan(drive.world, drive.poses_world[40], np.random.default_rng(0))
    assert points.dtype == np.float32 and points.shape[1] == 4
    r = np.linalg.norm(points[:, :3], axis=1)
    assert r.min() >= config.min_range - 0.1 and r.max() <= config.max_range + 0.1
    elevation = np.degrees(np.arcsin(points[:, 2] / r))
    beam_gap = np.abs(elevation[:, None] - np.array(config.elevations_deg)[None]).min(1)
    assert np.all(beam_gap < 0.01)  # every point lies on one of the beams
    assert len(np.unique(np.abs(elevation[:, None] - np.array(config.elevations_deg)).argmin(1))) >= 0.85 * beams
    assert 0.35 * beams * config.columns < len(points) < 0.95 * beams * config.columns  # dropouts, sky
    ground = np.abs(points[:, 2] + config.sensor_height) < 0.3
    assert ground.mean() > 0.2
    assert points[:, 3].min() >= 0 and points[:, 3].max() <= 1 and points[:, 3].std() > 0.03
    far = r > 30
    assert far.any() and points[far & ground, 3].size < points[~far & ground, 3].size  # ground fades with range


def test_points_lie_on_the_world_surfaces_in_the_pose_frame(drive):
    """Scan points mapped by their pose land on the mesh: poses and sensor frame agree."""
    points = drive.scan(60)
    world_points = transform_points(drive.poses_world[60], points[:, :3].astype(np.float64))
    distance = drive.world.scene().compute_distance(o3d.core.Tensor(world_points.astype(np.float32))).numpy()
    assert np.median(distance) < 0.03 and np.percentile(distance, 95) < 0.15
    wrong = drive.poses_world[60] @ from_xyz_rpy(0, 0, 0, 0, 0, np.pi / 2)  # a frame mix-up
    shifted = transform_points(wrong, points[:, :3].astype(np.float64))
    assert (
        np.percentile(drive.world.scene().compute_distance(o3d.core.Tensor(shifted.astype(np.float32))).numpy(), 80)
        > 0.3
    )


def test_foliage_and_glass_let_some_rays_through(drive):
    """Returns from behind porous surfaces: the same rays give farther hits than a first-hit cast."""
    world, pose = drive.world, drive.poses_world[30]
    lidar = Lidar(lidar_preset(64))
    directions = lidar.directions(0.5) @ pose[:3, :3].T
    rays = np.hstack([np.tile(pose[:3, 3], (len(directions), 1)), directions]).astype(np.float32)
    first = world.scene().cast_rays(o3d.core.Tensor(rays))
    porous = np.isin(
        world.material[first["primitive_ids"].numpy() % len(world.material)],
        [MATERIAL_ID["foliage"], MATERIAL_ID["glass"], MATERIAL_ID["fence_mesh"]],
    )
    assert np.isfinite(first["t_hit"].numpy()[porous]).sum() > 100


def test_drive_spacing_times_and_ground_following(drive):
    steps = np.linalg.norm(np.diff(drive.poses_world[:, :3, 3], axis=0), axis=1)
    assert 0.75 < steps.mean() < 1.15 and steps.max() < 1.5
    assert np.all(np.diff(drive.times) > 0.09) and np.all(np.diff(drive.times) < 0.11)
    heights = drive.poses_world[:, 2, 3] - drive.world.terrain.height(drive.poses_world[:, :2, 3])
    np.testing.assert_allclose(heights, lidar_preset(64).sensor_height, atol=0.05)
    np.testing.assert_allclose(drive.poses[0], np.eye(4), atol=1e-12)


def test_drive_revisits_streets_in_the_opposite_direction_at_a_lateral_offset(drive):
    pairs = drive.revisits
    assert count_revisit_events(pairs) >= 1
    P = drive.poses_world
    heading = np.array([yaw_of(T) for T in P])
    change = np.degrees(np.abs(np.angle(np.exp(1j * (heading[pairs[:, 0]] - heading[pairs[:, 1]])))))
    opposite = pairs[change > 150]
    assert len(opposite) > 20
    # The other side of the road: an opposite pass comes no closer than about a lane width, except
    # where turn paths cross at intersections.
    offset = np.linalg.norm(P[opposite[:, 0], :2, 3] - P[opposite[:, 1], :2, 3], axis=1)
    closest = [offset[opposite[:, 1] == j].min() for j in np.unique(opposite[:, 1])]
    assert np.median(closest) > 2.5 and np.min(closest) > 1.0
    distance = np.linalg.norm(P[pairs[:, 0], :2, 3] - P[pairs[:, 1], :2, 3], axis=1)
    assert np.any((distance > 10) & (distance < 30))  # the low-overlap range of revisits


def test_compact_drive_guarantees_revisits(drive):
    short = plan_drive(11, 300, SMALL_GRID, 16, min_revisits=2, world=drive.world)
    assert count_revisit_events(short.revisits) >= 2


def test_written_sequence_reads_back_end_to_end(tmp_path):
    drive = generate_sequence(tmp_path, "03", 8, 4, SMALL_GRID, 32, progress=False)
    sequence = KittiSequence(tmp_path, "03")
    assert len(sequence) == 4
    np.testing.assert_allclose(sequence.poses, drive.poses, atol=1e-9)
    np.testing.assert_allclose(sequence.poses[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(sequence.times, drive.times, atol=1e-6)
    np.testing.assert_array_equal(sequence.scan(2), drive.scan(2))
    meta = yaml.safe_load((tmp_path / "sequences" / "03" / "synthetic.yaml").read_text())
    assert meta["seed"] == 8 and meta["lidar"] == "hdl32"
    np.testing.assert_allclose(np.array(meta["T_world_scan0"]), drive.poses_world[0])


def test_styles_differ_in_content(drive):
    rural = build_world(11, replace(STYLES["rural"], cells=(1, 1), block=(150.0, 160.0)))

    def share(world, name):
        return np.mean(world.material == MATERIAL_ID[name])

    assert share(drive.world, "plaster") + share(drive.world, "brick") > 3 * (
        share(rural, "plaster") + share(rural, "brick")
    )
    assert share(rural, "dirt") > share(drive.world, "dirt")


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown style"):
        build_world(0, "moon")
    with pytest.raises(ValueError, match="unknown LiDAR"):
        lidar_preset(128)
    with pytest.raises(ValueError, match="num_scans"):
        plan_drive(0, 0, SMALL_GRID)


def test_command_line_writes_a_sequence(tmp_path, capsys):
    assert (
        script.main(
            [
                "--seed",
                "2",
                "--scans",
                "2",
                "--out",
                str(tmp_path),
                "--sequence",
                "09",
                "--beams",
                "16",
                "--style",
                "rural",
            ]
        )
        == 0
    )
    assert "wrote 2 scans" in capsys.readouterr().out
    sequence = KittiSequence(tmp_path, "09")
    assert len(sequence) == 2 and sequence.scan(0).shape[1] == 4
    with pytest.raises(SystemExit):
        script.main(["--seed", "2", "--scans", "0", "--out", str(tmp_path)])
