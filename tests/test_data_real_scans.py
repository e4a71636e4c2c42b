"""Real LiDAR scans (../shared/real beside the repository, see its README): the HDL-64E drive converted to the
KITTI layout and to a bag, and replayed; the HDL-32E pair registered with the shipped weights and defaults.

Sources: udacity/SFND_Lidar_Obstacle_Detection (KITTI raw, CC BY-NC-SA 3.0) and koide3/small_gicp (MIT).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from predator_ros.bags import kitti_to_bag
from predator_ros.data.kitti import read_poses
from predator_ros.data.real_scans import DRIVE, HDL32_PAIR, KITTI_6, load_scans, real_dir
from predator_ros.data.synthetic.lidar import PRESETS
from predator_ros.data.synthetic.realism import RingScan, ring_cones, rings_from_laser_order
from predator_ros.geometry.metrics import registration_success, relative_rotation_error_deg, relative_translation_error
from predator_ros.geometry.transforms import from_xyz_rpy, invert, transform_points
from predator_ros.registration import PredatorRegistration
from predator_ros.replay import command as replay


@pytest.fixture(scope="module")
def real():
    try:
        return real_dir(Path(__file__).resolve().parents[1] / ".." / "shared" / "real")
    except FileNotFoundError as error:
        pytest.skip(f"{error}: the real-scan tests need ../shared/real next to the repository")


@pytest.fixture(scope="module")
def drive_bag(real, tmp_path_factory):
    """The drive unpacked into the KITTI layout by to_kitti.py (with the KISS-ICP poses) and converted to a bag."""
    root, bag = tmp_path_factory.mktemp("kitti"), tmp_path_factory.mktemp("bags") / "drive"
    subprocess.run(
        [
            sys.executable,
            str(real / "to_kitti.py"),
            str(real / f"{DRIVE}.npz"),
            str(root),
            "--poses",
            str(poses_file(real)),
        ],
        check=True,
        capture_output=True,
    )
    assert kitti_to_bag.main([str(root), "00", str(bag), "--no-progress"]) == 0
    return bag


def poses_file(real: Path) -> Path:
    return real / f"{DRIVE}_poses_kiss_icp.txt"


def replay_summary(bag: Path, out: Path, *settings: str) -> dict:
    """Replay with the node's default odometry (KISS-ICP on the clouds) and the settings; its summary.json."""
    assert replay.main([str(bag), "--out", str(out), "--kiss-icp", "--no-progress", "--no-plots", *settings]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == {"ok": True, "complete": True, "error": None}
    assert summary["input"]["odometry"] == {"source": "kiss_icp"}
    return summary


def test_real_drive_converts_to_a_bag_and_replays_at_the_defaults(real, drive_bag, tmp_path):
    """22 real scans at the defaults: every scan used, keyframes made, the trajectory within a few cm of the
    KISS-ICP poses file, no loop accepted on a 17 m drive without revisits."""
    summary = replay_summary(drive_bag, tmp_path)
    counts, evaluation = summary["counts"], summary["evaluation"]
    poses = read_poses(poses_file(real))
    assert counts["scans"] == counts["scans_read"] == len(poses) == 22 and not counts["clouds_skipped"]
    driven = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum()
    assert counts["keyframes"] >= driven / 2.5  # a keyframe every 1-2 m of driving
    assert evaluation["ate"]["keyframes"] == counts["keyframes"]
    assert evaluation["ate"]["odometry_rmse_m"] < 0.1 and evaluation["ate"]["corrected_rmse_m"] < 0.1
    predator = evaluation["methods"]["predator"]
    assert predator["false_positives"] == 0 and predator["accepted"] == predator["correct"]


@pytest.mark.slow
def test_real_drive_loops_forced_open_are_verified_and_all_correct(drive_bag, tmp_path):
    """With the loop gates opened (candidates 5 m back, one per keyframe), PREDATOR verifies real pairs in the
    pipeline: the acceptance takes most and every accepted one agrees with the KISS-ICP poses (16/16 when
    written, median RTE 3 cm). 7 verified since candidates aimed within SAME_PLACE_IDS of a place just closed are
    skipped (candidates.py; before, that window was loop.min_interval, here 1)."""
    gates = ["loop.min_time_gap=0.5", "loop.min_travel=5", "loop.min_interval=1", "loop.max_candidates=1"]
    summary = replay_summary(drive_bag, tmp_path, *[arg for gate in gates for arg in ("--set", gate)])
    predator = summary["evaluation"]["methods"]["predator"]
    assert predator["verified"] >= 7 and predator["accepted"] >= 0.75 * predator["verified"]
    assert predator["false_positives"] == 0 and predator["median_rte_m"] < 0.2
    assert summary["evaluation"]["ate"]["corrected_rmse_m"] < 0.1


def test_real_hdl32_pair_registers_with_the_shipped_weights(real):
    """The HDL-32E pair as recorded: within a few cm of the reference (identity is 0.50 m and 0.71 deg off, so
    the bound is not met for free). With its source turned 90 deg and moved 5 m (no prior helps) it stays within
    the KITTI criteria; there the estimate was 9 cm and 1.2 deg off (2 cm and 0.2 deg at most other such poses)."""
    source, target = (scan[:, :3].astype(np.float64) for scan in load_scans(real / f"{HDL32_PAIR}.npz"))
    T_reference = np.loadtxt(real / f"{HDL32_PAIR}_T_target_source.txt")
    registration = PredatorRegistration()
    T = registration.register(source, target).T_target_source
    assert relative_translation_error(T[:3, 3], T_reference[:3, 3]) < 0.1
    assert relative_rotation_error_deg(T, T_reference) < 0.5
    T_moved_source = from_xyz_rpy(3.0, -4.0, 0.0, 0.0, 0.0, np.pi / 2)
    T_target_moved = T_reference @ invert(T_moved_source)
    T = registration.register(transform_points(T_moved_source, source), target).T_target_source
    assert registration_success(T, T_target_moved)  # the KITTI criteria: RTE < 2 m, RRE < 5 deg
    assert relative_translation_error(T[:3, 3], T_target_moved[:3, 3]) < 0.2


def test_real_hdl64_scans_have_the_rings_of_the_measured_preset(real):
    """Every real HDL-64E scan splits into 64 rings, and their cones are hdl64_measured's table."""
    config = PRESETS["hdl64_measured"]
    scans = [*load_scans(real / f"{DRIVE}.npz")[::2], *load_scans(real / f"{KITTI_6}.npz")]
    rings = [rings_from_laser_order(scan) for scan in scans]
    # none split or merged: a ring holds at most the 2150 columns, and even the lowest, half hidden by the car, 700+
    assert all(ring.max() == 63 and np.all((np.bincount(ring) > 700) & (np.bincount(ring) < 2200)) for ring in rings)
    elevation, height = ring_cones([RingScan(s, ring, 64, config.columns) for s, ring in zip(scans, rings)])
    np.testing.assert_allclose(elevation, config.elevations_deg, atol=0.03)
    np.testing.assert_allclose(height, config.beam_heights_m, atol=0.02)
