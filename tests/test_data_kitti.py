"""KITTI odometry I/O: exact formats, the Tr convention, and clear errors for bad files."""

from __future__ import annotations

import numpy as np
import pytest

from predator_ros.data.kitti import (
    KittiFormatError,
    KittiSequence,
    read_calib,
    read_poses,
    read_times,
    read_velodyne_bin,
    write_sequence,
    write_velodyne_bin,
)
from predator_ros.geometry.transforms import from_xyz_rpy

# Tr of KITTI odometry sequence 00 (velodyne -> camera-0), not exactly orthonormal like the real one.
TR_00 = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
        [0, 0, 0, 1],
    ]
)


def velodyne_drive(n: int) -> np.ndarray:
    """Poses of a car turning left while climbing, T_0 = I."""
    return np.array([from_xyz_rpy(2.0 * i, 0.1 * i**2, 0.05 * i, 0.01 * i, -0.02 * i, 0.1 * i) for i in range(n)])


def random_scans(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    return [rng.normal(0, 10, (int(rng.integers(50, 200)), 4)).astype(np.float32) for _ in range(n)]


def test_velodyne_bin_round_trip_is_bit_exact(tmp_path):
    points = np.random.default_rng(0).normal(0, 30, (1234, 4)).astype(np.float32)
    write_velodyne_bin(tmp_path / "000000.bin", points)
    assert (tmp_path / "000000.bin").stat().st_size == 1234 * 16
    np.testing.assert_array_equal(read_velodyne_bin(tmp_path / "000000.bin"), points)
    assert read_velodyne_bin(tmp_path / "000000.bin").dtype == np.float32


def test_velodyne_bin_rejects_missing_truncated_and_wrong_shape(tmp_path):
    with pytest.raises(KittiFormatError, match="not found"):
        read_velodyne_bin(tmp_path / "nope.bin")
    np.zeros(10, np.float32).tofile(tmp_path / "cut.bin")  # 40 bytes: 2.5 points
    with pytest.raises(KittiFormatError, match="multiple of 16"):
        read_velodyne_bin(tmp_path / "cut.bin")
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        write_velodyne_bin(tmp_path / "bad.bin", np.zeros((5, 3)))
    assert not (tmp_path / "bad.bin").exists()


def test_tr_convention_round_trip_through_camera_poses_file(tmp_path):
    """Velodyne poses -> poses/NN.txt as camera poses Tr T inv(Tr) -> read back equal."""
    poses = velodyne_drive(6)
    write_sequence(tmp_path, "07", random_scans(6, np.random.default_rng(1)), poses, np.arange(6) * 0.1, TR_00)
    camera = read_poses(tmp_path / "poses" / "07.txt")
    np.testing.assert_allclose(camera, TR_00 @ poses @ np.linalg.inv(TR_00), atol=1e-10)
    np.testing.assert_allclose(camera[0], np.eye(4), atol=1e-12)  # like real KITTI, P_0 = I
    # Camera and velodyne poses differ (the frames are rotated), so a swapped convention would fail:
    assert np.abs(camera[3][:3, 3] - poses[3][:3, 3]).max() > 1.0
    sequence = KittiSequence(tmp_path, "07")
    np.testing.assert_allclose(sequence.poses, poses, atol=1e-9)
    np.testing.assert_allclose(sequence.Tr, TR_00, atol=1e-12)


def test_sequence_reads_scans_times_and_iterates(tmp_path):
    scans = random_scans(4, np.random.default_rng(2))
    times = np.array([0.0, 0.103661, 0.207321, 0.311])
    write_sequence(tmp_path, "00", iter(scans), velodyne_drive(4), times, TR_00, progress=True)
    sequence = KittiSequence(tmp_path, "00")
    assert len(sequence) == 4
    for expected, got in zip(scans, sequence):
        np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(sequence.scan(-1), scans[-1])
    np.testing.assert_allclose(sequence.times, times, rtol=1e-6)
    with pytest.raises(IndexError):
        sequence.scan(4)
    calib = read_calib(tmp_path / "sequences" / "00" / "calib.txt")
    assert set(calib) == {"P0", "P1", "P2", "P3", "Tr"} and calib["P2"].shape == (3, 4)


def test_sequence_without_poses_file_has_no_poses(tmp_path):
    write_sequence(tmp_path, "11", random_scans(2, np.random.default_rng(3)), velodyne_drive(2), [0.0, 0.1], TR_00)
    (tmp_path / "poses" / "11.txt").unlink()
    sequence = KittiSequence(tmp_path, "11")
    assert sequence.poses is None and len(sequence) == 2


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("calib.txt", "P0: 1 2 3\n", r"calib.txt:1: expected 12 numbers, got 3"),
        ("calib.txt", "P0: " + "1 " * 12 + "\nTr 1 2 3\n", r"calib.txt:2: expected 'KEY: v1"),
        ("poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n\n1 0 0 0 0 1 0 0 0 0 1 x\n", r"poses.txt:3: expected numbers"),
        ("times.txt", "0.0\n0.1 0.2\n", r"times.txt:2: expected 1 numbers, got 2"),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path, name, text, message):
    (tmp_path / name).write_text(text)
    reader = {"calib.txt": read_calib, "poses.txt": read_poses, "times.txt": read_times}[name]
    with pytest.raises(KittiFormatError, match=message):
        reader(tmp_path / name)


def test_sequence_errors_for_missing_parts_and_mismatched_lengths(tmp_path):
    with pytest.raises(KittiFormatError, match="sequence directory not found"):
        KittiSequence(tmp_path, "05")
    write_sequence(tmp_path, "05", random_scans(3, np.random.default_rng(4)), velodyne_drive(3), [0, 0.1, 0.2], TR_00)
    times = tmp_path / "sequences" / "05" / "times.txt"
    times.write_text("0.0\n0.1\n")
    with pytest.raises(KittiFormatError, match="2 entries for 3 scans"):
        KittiSequence(tmp_path, "05")
    times.write_text("0.0\n0.1\n0.2\n")
    calib = tmp_path / "sequences" / "05" / "calib.txt"
    calib.write_text("\n".join(line for line in calib.read_text().splitlines() if not line.startswith("Tr")))
    with pytest.raises(KittiFormatError, match="no 'Tr:' line"):
        KittiSequence(tmp_path, "05")
    with pytest.raises(ValueError, match="3 scans written for 4 poses"):
        write_sequence(tmp_path, "06", random_scans(3, np.random.default_rng(5)), velodyne_drive(4), np.zeros(4), TR_00)
