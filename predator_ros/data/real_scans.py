"""The real LiDAR scans of `../shared/real/` (next to the repository; not part of it): loading and provenance.

The folder holds a few real scans recorded by others (its README.md): 22 consecutive scans of an urban drive
and 6 consecutive KITTI odometry scans (Velodyne HDL-64E), and one HDL-32E pair with its reference alignment.
Each `.npz` holds `xyz_cm_000`, `intensity_000`, ... per scan: int16 centimetres in the sensor frame, uint8
intensity (0-255 for 0-1). The HDL-32E scans are organised (column by column, the 32 lasers in firing order)
and keep missing returns as points at the origin; the HDL-64E scans are ordered laser by laser and hold only
returns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# Where the folder lies seen from the repository root (commands run there): beside the clone, as in CI.
DEFAULT_REAL_DIR = Path("../shared/real")

DRIVE = "hdl64_drive_22"  # + _poses_kiss_icp.txt: KISS-ICP odometry, an estimate
KITTI_6 = "hdl64_kitti_6"
HDL32_PAIR = "hdl32_pair"  # scan 0 the source, scan 1 the target; + _T_target_source.txt

CREDITS = (
    "`hdl64_drive_22`: udacity/SFND_Lidar_Obstacle_Detection, `src/sensors/data/pcd/data_1` (MIT; the scans come "
    "from the KITTI raw data set, CC BY-NC-SA 3.0); `hdl64_kitti_6`: url-kaist/patchwork-plusplus, `data/` (KITTI "
    "odometry, CC BY-NC-SA 3.0); `hdl32_pair`: koide3/small_gicp, `data/source.ply`, `target.ply`, "
    "`T_target_source.txt` (MIT)"
)


def real_dir(path: str | Path = DEFAULT_REAL_DIR) -> Path:
    """The folder of real scans, resolved; FileNotFoundError if it holds none."""
    folder = Path(path)
    if not (folder / f"{DRIVE}.npz").is_file():
        raise FileNotFoundError(f"no real scans in {folder.resolve()} (expected {DRIVE}.npz there; see its README)")
    return folder.resolve()


def load_scans(archive: str | Path, keep_missing: bool = False) -> list[np.ndarray]:
    """Scans (N, 4) float32 x, y, z, intensity in [0, 1], in archive order; without `keep_missing` the points
    at the origin (missing returns of an organised scan) are dropped."""
    data = np.load(archive)
    count = len([key for key in data.files if key.startswith("xyz_cm_")])
    scans = []
    for k in range(count):
        xyz = data[f"xyz_cm_{k:03d}"].astype(np.float32) / 100.0
        scan = np.column_stack([xyz, data[f"intensity_{k:03d}"].astype(np.float32) / 255.0])
        scans.append(scan if keep_missing else scan[np.any(xyz != 0, axis=1)])
    return scans
