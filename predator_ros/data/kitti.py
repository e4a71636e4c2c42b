"""KITTI odometry format: velodyne .bin scans, calib.txt, times.txt and poses/NN.txt.

Layout of a dataset root::

    sequences/NN/velodyne/000000.bin   float32 (x, y, z, reflectance) per point, velodyne frame
    sequences/NN/calib.txt             "P0: ..." .. "P3: ..." (3x4) and "Tr: ..." (velodyne -> camera-0)
    sequences/NN/times.txt             one timestamp (s) per scan
    poses/NN.txt                       camera-0 poses P_i = T_cam0_cami, 12 values (3x4 row-major) a line

Poses are given for the left camera, so the velodyne pose is the conjugate
T_velo0_veloi = inv(Tr) @ P_i @ Tr. Real test sequences (11-21) have no poses file.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from tqdm import tqdm

POINT_FIELDS = 4  # x, y, z, reflectance
POINT_BYTES = POINT_FIELDS * 4

# Camera projection matrices of KITTI odometry sequence 00: written so that tools reading the full
# calib.txt (P0..P3) accept our synthetic sequences. Our LiDAR-only code never uses them.
_KITTI_P = {
    "P0": [718.856, 0, 607.1928, 0, 0, 718.856, 185.2157, 0, 0, 0, 1, 0],
    "P1": [718.856, 0, 607.1928, -386.1448, 0, 718.856, 185.2157, 0, 0, 0, 1, 0],
    "P2": [718.856, 0, 607.1928, 45.38225, 0, 718.856, 185.2157, -0.1130887, 0, 0, 1, 0.003779761],
    "P3": [718.856, 0, 607.1928, -337.2877, 0, 718.856, 185.2157, 2.369057, 0, 0, 1, 0.004915215],
}


class KittiFormatError(ValueError):
    """A KITTI file is missing, truncated or has a malformed line."""


def read_velodyne_bin(path: str | os.PathLike) -> np.ndarray:
    """Points (N, 4) float32 of one velodyne scan; raises KittiFormatError if missing or truncated."""
    path = Path(path)
    if not path.is_file():
        raise KittiFormatError(f"{path}: velodyne scan not found")
    size = path.stat().st_size
    if size % POINT_BYTES:
        raise KittiFormatError(
            f"{path}: size {size} bytes is not a multiple of {POINT_BYTES} "
            "(x, y, z, reflectance float32); the file is truncated or not a KITTI scan"
        )
    return np.fromfile(path, dtype="<f4").reshape(-1, POINT_FIELDS)


def write_velodyne_bin(path: str | os.PathLike, points_xyzr: np.ndarray) -> None:
    """Write (N, 4) points as little-endian float32; via a temporary file so a crash leaves no torn scan."""
    points = np.asarray(points_xyzr)
    if points.ndim != 2 or points.shape[1] != POINT_FIELDS:
        raise ValueError(f"points must have shape (N, 4) (x, y, z, reflectance), got {points.shape}")
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    np.ascontiguousarray(points, dtype="<f4").tofile(tmp)
    os.replace(tmp, path)


def _parse_floats(path: Path, line_number: int, text: str, count: int | None) -> np.ndarray:
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        raise KittiFormatError(f"{path}:{line_number}: expected numbers, got {text.strip()!r}") from None
    if count is not None and len(values) != count:
        raise KittiFormatError(f"{path}:{line_number}: expected {count} numbers, got {len(values)}")
    return values


def _lines(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, text) of the non-blank lines of a text file that must exist."""
    if not path.is_file():
        raise KittiFormatError(f"{path}: file not found")
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            if line.strip():
                yield number, line


def _to_4x4(values: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :] = values.reshape(3, 4)
    return T


def read_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Calibration matrices by key: `Tr` as 4x4 (velodyne -> camera-0), projections P0..P3 as 3x4."""
    path = Path(path)
    calib = {}
    for number, line in _lines(path):
        key, sep, rest = line.partition(":")
        if not sep or not key.strip():
            raise KittiFormatError(f"{path}:{number}: expected 'KEY: v1 ... v12', got {line.strip()!r}")
        values = _parse_floats(path, number, rest, 12)
        key = key.strip()
        calib[key] = _to_4x4(values) if key == "Tr" else values.reshape(3, 4)
    return calib


def read_poses(path: str | os.PathLike) -> np.ndarray:
    """Camera-0 poses (N, 4, 4) float64 from 3x4 row-major lines."""
    path = Path(path)
    poses = [_to_4x4(_parse_floats(path, number, line, 12)) for number, line in _lines(path)]
    return np.array(poses, dtype=np.float64).reshape(-1, 4, 4)


def read_times(path: str | os.PathLike) -> np.ndarray:
    """Scan timestamps (N,) float64 in seconds."""
    path = Path(path)
    return np.array([_parse_floats(path, number, line, 1)[0] for number, line in _lines(path)], dtype=np.float64)


def velodyne_poses(camera_poses: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """T_world_velodyne_i = inv(Tr) @ P_i @ Tr for camera-0 poses P_i; a general inverse, as real Tr
    matrices are only orthonormal to about 1e-4."""
    return np.linalg.inv(Tr) @ camera_poses @ Tr


def camera_poses(poses_velodyne: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """P_i = Tr @ T_i @ inv(Tr), the inverse of `velodyne_poses`."""
    return Tr @ poses_velodyne @ np.linalg.inv(Tr)


class KittiSequence:
    """One odometry sequence: `len(seq)`, `seq.scan(i)`, `seq.times`, `seq.Tr`, `seq.poses` (velodyne
    frame, None when the dataset has no poses file), and iteration over the scans."""

    def __init__(self, root: str | os.PathLike, sequence: str):
        self.root = Path(root)
        self.sequence = str(sequence)
        self.directory = self.root / "sequences" / self.sequence
        if not self.directory.is_dir():
            raise KittiFormatError(f"{self.directory}: sequence directory not found")
        self.scan_paths = sorted((self.directory / "velodyne").glob("*.bin"))
        if not self.scan_paths:
            raise KittiFormatError(f"{self.directory / 'velodyne'}: no .bin scans found")
        calib = read_calib(self.directory / "calib.txt")
        if "Tr" not in calib:
            raise KittiFormatError(f"{self.directory / 'calib.txt'}: no 'Tr:' line (velodyne -> camera-0)")
        self.Tr = calib["Tr"]
        self.calib = calib
        self.times = read_times(self.directory / "times.txt")
        self._check_length(self.times, self.directory / "times.txt")
        poses_path = self.root / "poses" / f"{self.sequence}.txt"
        self.poses = None
        if poses_path.is_file():
            self.camera_poses = read_poses(poses_path)
            self._check_length(self.camera_poses, poses_path)
            self.poses = velodyne_poses(self.camera_poses, self.Tr)

    def _check_length(self, values: np.ndarray, path: Path) -> None:
        if len(values) != len(self.scan_paths):
            raise KittiFormatError(f"{path}: {len(values)} entries for {len(self.scan_paths)} scans")

    def __len__(self) -> int:
        return len(self.scan_paths)

    def scan(self, i: int) -> np.ndarray:
        """Points (N, 4) float32 (x, y, z, reflectance) of scan i, in its velodyne frame."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"scan index {i} out of range for {len(self)} scans")
        return read_velodyne_bin(self.scan_paths[i])

    def __iter__(self) -> Iterator[np.ndarray]:
        return (self.scan(i) for i in range(len(self)))

    def __repr__(self) -> str:
        return (
            f"KittiSequence({str(self.root)!r}, {self.sequence!r}, scans={len(self)}, poses={self.poses is not None})"
        )


def _format_row(values: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.ravel(values))


def write_sequence(
    root: str | os.PathLike,
    sequence: str,
    scans: Iterable[np.ndarray],
    poses_velodyne: np.ndarray,
    times: np.ndarray,
    Tr: np.ndarray,
    *,
    progress: bool = False,
) -> Path:
    """Write a complete KITTI odometry sequence; returns the sequence directory.

    `poses_velodyne` (N, 4, 4) are T_world_velodyne_i; the poses file gets the camera-0 poses
    P_i = Tr @ T_i @ inv(Tr) (so P_0 = I when T_0 = I, as in real KITTI). `scans` may be a generator:
    each scan is written as it comes, and a count that does not match the poses raises ValueError.
    """
    poses_velodyne = np.asarray(poses_velodyne, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    Tr = np.asarray(Tr, dtype=np.float64)
    if poses_velodyne.ndim != 3 or poses_velodyne.shape[1:] != (4, 4):
        raise ValueError(f"poses_velodyne must have shape (N, 4, 4), got {poses_velodyne.shape}")
    if times.shape != (len(poses_velodyne),):
        raise ValueError(f"times must have shape ({len(poses_velodyne)},), got {times.shape}")
    if Tr.shape != (4, 4):
        raise ValueError(f"Tr must be 4x4, got {Tr.shape}")
    root = Path(root)
    directory = root / "sequences" / str(sequence)
    (directory / "velodyne").mkdir(parents=True, exist_ok=True)
    (root / "poses").mkdir(parents=True, exist_ok=True)

    count = 0
    for count, points in enumerate(
        tqdm(scans, total=len(poses_velodyne), desc=f"sequence {sequence}", unit="scan", disable=not progress), start=1
    ):
        if count > len(poses_velodyne):
            raise ValueError(f"more scans than the {len(poses_velodyne)} poses given")
        write_velodyne_bin(directory / "velodyne" / f"{count - 1:06d}.bin", points)
    if count != len(poses_velodyne):
        raise ValueError(f"{count} scans written for {len(poses_velodyne)} poses")

    calib_lines = [f"{key}: {_format_row(values)}" for key, values in _KITTI_P.items()]
    calib_lines.append(f"Tr: {_format_row(Tr[:3])}")
    (directory / "calib.txt").write_text("\n".join(calib_lines) + "\n")
    (directory / "times.txt").write_text("".join(f"{t:.6e}\n" for t in times))
    P = camera_poses(poses_velodyne, Tr)
    (root / "poses" / f"{sequence}.txt").write_text("".join(_format_row(p[:3]) + "\n" for p in P))
    return directory
