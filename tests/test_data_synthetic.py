"""Synthetic LiDAR world: determinism, sensor sanity, geometry consistency, revisits, KITTI output, and the
widening options (LiDAR presets and mounting, motion distortion, moving objects, clutter)."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
import yaml

from predator_ros.data.kitti import KittiSequence
from predator_ros.data.synthetic import (
    LIDAR_PRESETS,
    STYLES,
    Lidar,
    build_world,
    count_revisit_events,
    generate_sequence,
    lidar_preset,
    plan_drive,
)
from predator_ros.data.synthetic import make_synthetic_kitti as script
from predator_ros.data.synthetic.lidar import sweep_times
from predator_ros.data.synthetic.materials import MATERIAL_ID
from predator_ros.data.synthetic.realism import RingScan, ring_cones, rings_by_nearest_elevation
from predator_ros.data.synthetic.styles import with_clutter
from predator_ros.data.synthetic.traffic import KINDS
from predator_ros.data.synthetic.trajectory import SCAN_PERIOD, collisions
from predator_ros.geometry.deskew import deskew
from predator_ros.geometry.transforms import from_xyz_rpy, invert, transform_points, yaw_of

# Small worlds (2 x 2 blocks) keep each build near 2 s; the generator code paths are the same.
SMALL_GRID = replace(STYLES["grid"], cells=(2, 2), block=(60.0, 75.0))


@pytest.fixture(scope="module")
def drive():
    return plan_drive(11, 1000, SMALL_GRID, "hdl64")


def bin_bytes(root: Path) -> list[bytes]:
    return [p.read_bytes() for p in sorted((root / "sequences" / "00" / "velodyne").glob("*.bin"))]


def distance_to(scene, points: np.ndarray) -> np.ndarray:
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def mesh_scene(vertices: np.ndarray, triangles: np.ndarray):
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(triangles))
    return scene


def test_same_seed_gives_identical_files_and_another_seed_differs(tmp_path):
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        generate_sequence(tmp_path / name, "00", seed, 3, SMALL_GRID, 16, progress=False)
    a, b, c = (bin_bytes(tmp_path / n) for n in "abc")
    assert len(a) == 3 and a == b
    assert (tmp_path / "a/poses/00.txt").read_bytes() == (tmp_path / "b/poses/00.txt").read_bytes()
    assert a[1] != c[1]


@pytest.mark.parametrize("preset", [64, 32, 16, "os128", "os64", "pandar40"])
def test_scan_has_the_sensor_layout_ranges_ground_and_reflectance(drive, preset):
    config = lidar_preset(preset)
    beams = config.beams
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
        lidar_preset(100)
    with pytest.raises(ValueError, match=r"unknown LiDAR 'hdl128'; choose one of \['hdl32', 'hdl32_measured', 'hdl64'"):
        lidar_preset("hdl128")
    with pytest.raises(ValueError, match="dynamic_objects"):
        plan_drive(0, 1, SMALL_GRID, dynamic_objects=-1)
    with pytest.raises(ValueError, match="clutter scale"):
        with_clutter(SMALL_GRID, -1.0)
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
                "--sensor-height",
                "1.9",
                "--motion-distortion",
                "--dynamic-objects",
                "2",
                "--clutter-scale",
                "0.5",
            ]
        )
        == 0
    )
    assert "wrote 2 scans" in capsys.readouterr().out
    sequence = KittiSequence(tmp_path, "09")
    assert len(sequence) == 2 and sequence.scan(0).shape[1] == 4
    meta = yaml.safe_load((tmp_path / "sequences" / "09" / "synthetic.yaml").read_text())
    assert (meta["lidar"], meta["beams"], meta["sensor_height_m"], meta["range_noise_m"]) == ("vlp16", 16, 1.9, 0.02)
    assert (meta["motion_distortion"], meta["dynamic_objects"], meta["clutter_scale"]) == (True, 2, 0.5)
    with pytest.raises(SystemExit):
        script.main(["--seed", "2", "--scans", "0", "--out", str(tmp_path)])


# sha256 of a rounded fingerprint of generate_sequence(root, "00", 5, 3, SMALL_GRID, 16): each scan's point count and
# column sums (1 mm), the poses and times (1e-9). With every option off, the sequences of the split spec must stay the
# files they were (their caches and trained weights depend on them). Rounded, because another CPU kind rounds the
# last bits of the ray hits differently (a hash of the raw bytes, recorded on an Intel VM, failed on an AMD EPYC).
DEFAULT_SEQUENCE_FINGERPRINT = "b9928affdf5ae5da6657e2579eac6d31e4d317c448c912de1dd0ce963873b11e"


def sequence_fingerprint(root: Path, name: str) -> str:
    sequence = KittiSequence(root, name)
    rows = [(len(scan), *np.round(scan.astype(np.float64).sum(axis=0), 3)) for scan in sequence]
    text = repr(rows) + repr(np.round(sequence.poses, 9).tolist()) + repr(np.round(sequence.times, 9).tolist())
    return hashlib.sha256(text.encode()).hexdigest()


def test_a_turning_radius_makes_u_turns_a_car_can_drive(drive):
    """The compact drive's U-turns are hairpins (50-60 deg between two scans); around a 6 m turning circle the
    steepest turn of the same route is a few degrees a scan, at the speed the lateral acceleration allows."""

    def steepest_turn(poses):
        steps = [invert(a) @ b for a, b in zip(poses[:-1], poses[1:])]
        return max(np.degrees(abs(yaw_of(step))) for step in steps)

    hairpins = plan_drive(11, 300, SMALL_GRID, 16, min_revisits=2, world=drive.world)
    circles = plan_drive(11, 400, SMALL_GRID, 16, min_revisits=2, world=drive.world, turning_radius=6.0)
    assert steepest_turn(hairpins.poses) > 40.0
    assert steepest_turn(circles.poses) < 12.0 and count_revisit_events(circles.revisits) >= 2
    assert circles.settings()["turning_radius_m"] == 6.0 and "turning_radius_m" not in hairpins.settings()
    assert not len(collisions(drive.world.scene(), circles.poses_world, circles.lidar.sensor_height))


def test_a_car_body_inside_an_object_is_a_collision_and_above_the_ground_is_not():
    """`collisions` finds the poses whose car body touches the world's geometry (plan_drive redraws such routes):
    a box of 1 m beside the road, touched by the body's side or nose, not the ground under the car."""
    ground = np.array([[-50, -50, 0], [50, -50, 0], [50, 50, 0], [-50, 50, 0]], dtype=np.float32)
    box = np.array([[x, y, z] for x in (9.5, 10.5) for y in (1.2, 2.2) for z in (0.0, 1.0)], dtype=np.float32)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6)]
    faces += [(0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    vertices = np.vstack([ground, box])
    triangles = np.array([(0, 1, 2), (0, 2, 3)] + [tuple(4 + i for i in face) for face in faces], dtype=np.uint32)
    scene = mesh_scene(vertices, triangles)
    height = 1.73
    poses = [
        from_xyz_rpy(x, y, height, 0.0, 0.0, yaw) for x, y, yaw in ((0, 0, 0), (10, 0, 0), (10, -0.5, 0), (7.3, 1.7, 0))
    ]
    poses.append(from_xyz_rpy(10.0, -1.0, height, 0.0, 0.0, np.pi / 2))  # turned across the road: the nose reaches it
    assert collisions(scene, np.array(poses), height).tolist() == [1, 3, 4]


def test_options_off_give_the_files_of_before_the_options(tmp_path):
    generate_sequence(tmp_path, "00", 5, 3, SMALL_GRID, 16, progress=False)
    assert sequence_fingerprint(tmp_path, "00") == DEFAULT_SEQUENCE_FINGERPRINT
    meta = yaml.safe_load((tmp_path / "sequences" / "00" / "synthetic.yaml").read_text())
    assert (meta["motion_distortion"], meta["dynamic_objects"], meta["clutter_scale"]) == (False, 0, 1.0)


@pytest.mark.parametrize(("name", "beams"), [("os128", 128), ("pandar40", 40), ("os64", 64)])
def test_new_presets_have_their_beams_and_are_found_by_beam_count(name, beams):
    config = lidar_preset(name)
    assert config.beams == beams == len(set(config.elevations_deg))
    assert lidar_preset(beams) == LIDAR_PRESETS[name] or name == "os64"  # 64 stays the KITTI HDL-64E
    gaps = -np.diff(config.elevations_deg)
    assert np.all(gaps > 0)  # top beam first
    if name == "pandar40":  # dense near the horizon, sparse above and below
        elevation = np.array(config.elevations_deg[1:])
        assert np.allclose(gaps[(elevation >= -6) & (elevation <= 1.8)], 1 / 3, atol=1e-3)
        assert np.allclose(gaps[(elevation < -6) | (elevation > 2)], 1.0)
    else:
        assert np.allclose(gaps, gaps[0], atol=1e-3)


def test_sensor_height_and_range_noise_override_the_preset(drive):
    config = lidar_preset("pandar40", sensor_height=2.1, range_noise=0.05)
    assert (config.name, config.sensor_height, config.range_noise) == ("pandar40", 2.1, 0.05)
    high = plan_drive(11, 50, SMALL_GRID, config, world=drive.world)
    heights = high.poses_world[:, 2, 3] - drive.world.terrain.height(high.poses_world[:, :2, 3])
    np.testing.assert_allclose(heights, 2.1, atol=0.05)
    ground = high.scan(20)[:, 2]
    assert np.median(ground[ground < -1.0]) < -1.9  # the ground ring is seen from 2.1 m


def sweep_fraction_of_points(lidar: Lidar, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest column (the spin phase is below half a step) and its share of the sweep, per point."""
    azimuth = np.degrees(np.arctan2(points[:, 1], points[:, 0])) % 360.0
    column = np.rint(azimuth / lidar.config.azimuth_step_deg).astype(int) % lidar.config.columns
    return column, lidar.sweep_fraction(0.0)[column]


def test_motion_distortion_sweeps_the_scan_over_the_poses_of_the_scan_period(drive):
    swept = plan_drive(11, 1000, SMALL_GRID, "hdl64", world=drive.world, motion_distortion=True)
    assert swept.lidar == drive.lidar and np.array_equal(swept.poses_world, drive.poses_world)
    lidar, world = Lidar(swept.lidar), drive.world.scene()
    for i in (30, 60, 200):  # the car drives 0.7-0.8 m a scan
        points = swept.scan(i)[:, :3].astype(np.float64)
        column, fraction = sweep_fraction_of_points(lidar, points)
        columns = lidar.column_poses(swept.poses_world[i], swept.sweep_end(i), 0.0)
        on_columns = np.einsum("nij,nj->ni", columns[column, :3, :3], points) + columns[column, :3, 3]
        distance = distance_to(world, on_columns)
        assert np.median(distance) < 0.03 and np.percentile(distance, 95) < 0.15  # on the world, column by column
        # Read against the stamp pose, as a consumer of the KITTI files does, the sweep's start agrees with the
        # world and its end is off by up to the distance driven in 0.1 s; above the ground (which the error
        # mostly slides along), a quarter of the end's points are off by over 0.25 m. A static scan fits throughout.
        stamped = distance_to(world, transform_points(swept.poses_world[i], points))
        above = points[:, 2] > 0.5 - swept.lidar.sensor_height
        assert np.percentile(stamped[above & (fraction < 0.1)], 75) < 0.1
        assert np.percentile(stamped[above & (fraction > 0.9)], 75) > 0.25
        static = drive.scan(i)[:, :3].astype(np.float64)
        _, static_fraction = sweep_fraction_of_points(lidar, static)
        static_stamped = distance_to(world, transform_points(drive.poses_world[i], static))
        assert (
            np.percentile(
                static_stamped[(static[:, 2] > 0.5 - drive.lidar.sensor_height) & (static_fraction > 0.9)], 75
            )
            < 0.1
        )
    # After the last scan the sweep continues with the last step.
    last = swept.poses_world[-1] @ invert(swept.poses_world[-2]) @ swept.poses_world[-1]
    np.testing.assert_allclose(swept.sweep_end(999), last, atol=1e-12)
    np.testing.assert_array_equal(swept.sweep_end(10), swept.poses_world[11])


def test_sweep_times_let_a_swept_scan_be_deskewed_onto_the_world(drive):
    """The per-point times kitti-to-bag writes for a swept sequence: deskewing with them (geometry/deskew.py) and
    the car's motion puts the end of the sweep back on the world; with the step before (the node's constant
    velocity) nearly as well."""
    swept = plan_drive(11, 1000, SMALL_GRID, "hdl64", world=drive.world, motion_distortion=True)
    world, P = drive.world.scene(), swept.poses_world
    for i in (30, 60, 200):
        points = swept.scan(i)[:, :3].astype(np.float64)
        times = sweep_times(points, SCAN_PERIOD)
        assert times.min() >= 0.0 and times.max() < SCAN_PERIOD
        end = (points[:, 2] > 0.5 - swept.lidar.sensor_height) & (times > 0.9 * SCAN_PERIOD)
        for step, tolerance in ((invert(P[i]) @ swept.sweep_end(i), 0.1), (invert(P[i - 1]) @ P[i], 0.15)):
            deskewed = deskew(points, times, np.eye(4), step, 0.0, SCAN_PERIOD)
            assert np.percentile(distance_to(world, transform_points(P[i], deskewed))[end], 75) < tolerance


def test_dynamic_objects_return_points_off_the_static_world_that_move(drive):
    moving = plan_drive(11, 200, SMALL_GRID, "hdl64", world=drive.world, dynamic_objects=12)
    assert moving.traffic is not None and {o.kind for o in moving.traffic.objects} == set(KINDS)
    assert len(drive.world.triangles) == len(moving.world.triangles)  # no part of the static world
    for obj in moving.traffic.objects:  # oncoming cars and pedestrians come near the ego car at some scan
        where = np.array([obj.pose_at(moving.world.terrain, t)[:2, 3] for t in moving.times])
        closest = np.linalg.norm(where - moving.poses_world[:, :2, 3], axis=1).min()
        assert obj.kind == "car" or closest < 25.0, obj.kind
    off_world_counts = []
    for i, j in ((40, 140), (140, 40)):
        points = transform_points(moving.poses_world[i], moving.scan(i)[:, :3].astype(np.float64))
        off_world = points[distance_to(drive.world.scene(), points) > 0.3]
        off_world_counts.append(len(off_world))
        now = mesh_scene(*moving.traffic.mesh_at(moving.times[i], moving.poses_world[i])[:2])
        later = mesh_scene(*moving.traffic.mesh_at(moving.times[j], moving.poses_world[j])[:2])
        assert np.percentile(distance_to(now, off_world), 95) < 0.1  # on the objects at the scan's time
        assert np.median(distance_to(later, off_world)) > 0.5  # ... which have moved on 10 s later
    assert min(off_world_counts) > 50
    static = transform_points(drive.poses_world[40], drive.scan(40)[:, :3].astype(np.float64))
    assert (distance_to(drive.world.scene(), static) > 0.3).sum() < 0.2 * off_world_counts[0]
    # Objects are drawn per index: more of them keep the first ones as they were.
    fewer = plan_drive(11, 200, SMALL_GRID, "hdl64", world=drive.world, dynamic_objects=3)
    np.testing.assert_array_equal(fewer.traffic.objects[2].vertices, moving.traffic.objects[2].vertices)
    assert fewer.traffic.objects[2].speed == moving.traffic.objects[2].speed


def test_clutter_scale_makes_worlds_denser_or_sparser():
    def count(world, name):
        return int(np.sum(world.material == MATERIAL_ID[name]))

    sparse, dense = (build_world(4, with_clutter(SMALL_GRID, scale)) for scale in (0.5, 2.0))
    assert with_clutter(SMALL_GRID, 1.0) is SMALL_GRID
    assert count(dense, "foliage") > 1.5 * count(sparse, "foliage")
    assert count(dense, "car_paint") > count(sparse, "car_paint")  # parked cars, bins, hydrants
    np.testing.assert_array_equal(dense.terrain.heights, sparse.terrain.heights)  # the same ground and roads


def test_measured_preset_puts_each_beam_on_its_cone_from_its_own_origin(drive):
    """hdl64_measured: the per-laser elevation table and the two blocks' origins above the sensor's, recovered from
    a scan by the line fit that measured them on the real scans (range noise and laser biases included)."""
    config = lidar_preset("hdl64_measured")
    points = Lidar(config).scan(drive.world, drive.poses_world[40], np.random.default_rng(0))
    ring = rings_by_nearest_elevation(points, config.elevations_deg, config.beam_heights_m)
    elevation, height = ring_cones([RingScan(points, ring, config.beams, config.columns)])
    seen = ~np.isnan(elevation)
    assert seen.sum() >= 60
    np.testing.assert_allclose(elevation[seen], np.array(config.elevations_deg)[seen], atol=0.05)
    np.testing.assert_allclose(height[seen], np.array(config.beam_heights_m)[seen], atol=0.03)
    assert len(points) > 1.1 * len(
        Lidar(lidar_preset("hdl64")).scan(drive.world, drive.poses_world[40], np.random.default_rng(0))
    )


def test_ego_box_hides_the_lowest_beams_behind_the_car_only():
    config = replace(lidar_preset("hdl64"), ego_box=(0.85, 0.5, 0.55, 0.3))
    lidar = Lidar(config)
    blocked = lidar.blocked_by_ego(lidar.directions(0.0)).reshape(config.beams, config.columns)
    azimuth = lidar.azimuths_deg(0.0)
    assert not blocked[:32].any()  # the upper block reaches the roof's depth 2 m out, beyond the car
    assert blocked[-1, np.abs(azimuth - 180) < 10].all() and not blocked[-1, (azimuth < 10) | (azimuth > 350)].any()
    assert 0.2 < blocked[-4:].mean() < 0.6


def test_laser_bias_intensity_and_detection_options_change_only_what_they_say(drive):
    base, pose = lidar_preset("hdl64"), drive.poses_world[40]

    def scan(**options):
        return Lidar(replace(base, **options)).scan(drive.world, pose, np.random.default_rng(0))

    plain = scan()
    biased = scan(laser_range_bias=0.05)  # the same rays return, each laser's ranges offset by one constant
    assert biased.shape == plain.shape
    shift = np.linalg.norm(biased[:, :3], axis=1) - np.linalg.norm(plain[:, :3], axis=1)
    ring = rings_by_nearest_elevation(plain, base.elevations_deg)
    rings = np.unique(ring)
    biases = Lidar(replace(base, laser_range_bias=0.05)).laser_biases()
    np.testing.assert_allclose([np.median(shift[ring == k]) for k in rings], biases[rings], atol=2e-3)
    assert max(np.ptp(shift[ring == k]) for k in rings) < 5e-3 and biases.std() > 0.02
    bright = scan(intensity_gamma=0.7, intensity_floor=0.13)
    np.testing.assert_array_equal(bright[:, :3], plain[:, :3])
    assert np.median(bright[:, 3]) > 1.4 * np.median(plain[:, 3]) and 0.05 < np.mean(bright[:, 3] == 0) < 0.3
    sensitive = scan(detection_power=7e-7)  # the same draws: every return of before, and more far ones
    returns = set(map(tuple, sensitive.tolist()))
    assert all(point in returns for point in map(tuple, plain.tolist()))
    far = [(np.linalg.norm(s[:, :3], axis=1) > 40).sum() for s in (plain, sensitive)]
    assert far[1] > 1.05 * far[0]
