"""Scan statistics that compare the generator's scans with real ones (docs/DATA.md, 'Real scans against the
generator'): per-ring elevation and returns, range noise on the ground, missing returns, intensity, and a rough
geometric split into ground, vegetation and cars. The same code measures real and synthetic scans.

Rings: a synthetic point's ring is its nearest beam elevation (points lie on the beams); a real HDL-64E scan of
KITTI is stored laser by laser, each laser's sweep starting just left of straight ahead, so a new ring starts
where the azimuth crosses 0 from the right; the HDL-32E pair is organised (32 lasers a column, in firing order),
its missing returns kept as points at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GROUND_CELL = 2.0  # m, cells of the ground estimate and of the plane fits
GROUND_BAND = 0.25  # m above a cell's lowest point that still count as ground
NOISE_RANGE = (4.0, 15.0)  # m from the sensor: ground cells whose plane residual is the range noise
CLASS_VOXEL = 0.2  # m: fractions are of occupied voxels (surface area), not of points, which crowd near the sensor


@dataclass
class RingScan:
    """One scan with a ring index per point; `columns` returns a ring would have with none missing."""

    points: np.ndarray  # (N, 4) x, y, z, intensity (NaN where the sensor gives none)
    ring: np.ndarray  # (N,) int, 0 = top beam
    beams: int
    columns: int


def rings_by_nearest_elevation(points: np.ndarray, elevations_deg, heights_m=None) -> np.ndarray:
    """Ring of each point of a synthetic scan: the beam whose cone it lies nearest, each beam's seen from its own
    origin `heights_m` above the sensor's (0 where None), the presets' order (top beam first)."""
    heights = np.zeros(len(elevations_deg)) if heights_m is None else np.asarray(heights_m)
    distance = np.linalg.norm(points[:, :2], axis=1)[:, None]
    seen = np.degrees(np.arctan2(points[:, 2:3] - heights[None], distance))
    return np.abs(seen - np.asarray(elevations_deg)[None]).argmin(1)


def rings_from_laser_order(points: np.ndarray) -> np.ndarray:
    """Ring of each point of a KITTI HDL-64E scan stored laser by laser, each a counter-clockwise sweep from
    just left of straight ahead: the azimuth unwrapped along the storage order grows by 360 deg a ring, and the
    rings are cut at the azimuth near ahead where the fewest points lie (between one sweep's end and the next
    one's start); a few points before the first cut or after the last belong to the sweep beside them. Rings
    are renumbered top beam first."""
    azimuth = np.degrees(np.arctan2(points[:, 1], points[:, 0]))
    steps = np.mod(np.diff(azimuth) + 180.0, 360.0) - 180.0
    unwrapped = azimuth[0] + np.concatenate([[0.0], np.cumsum(steps)])
    counts, edges = np.histogram(azimuth, bins=np.arange(-5.0, 10.01, 0.25))
    cut = edges[np.argmin(counts)] + 0.125
    ring = np.floor((unwrapped - cut) / 360.0).astype(int)
    ring -= ring.min()
    counts = np.bincount(ring)
    if counts[0] < 100:  # the first sweep started just before the cut: its first points belong to it
        ring = np.maximum(ring - 1, 0)
    if counts[-1] < 100:
        ring = np.minimum(ring, ring.max() - 1)
    order = np.argsort([-np.median(elevation_deg(points[ring == k])) for k in range(ring.max() + 1)])
    return np.argsort(order)[ring]


def elevation_deg(points: np.ndarray) -> np.ndarray:
    r = np.linalg.norm(points[:, :3], axis=1)
    return np.degrees(np.arcsin(points[:, 2] / np.maximum(r, 1e-9)))


def ring_cones(scans: list[RingScan]) -> tuple[np.ndarray, np.ndarray]:
    """Elevation (deg) and origin height (m) of each ring: every point of a laser lies on the cone
    z = h + d tan(elevation) over its horizontal distance d, whatever it hits, so a line fit of z over d (points
    beyond 2 m, refitted without the points 3 robust sigma off) gives both. A laser's origin above the sensor's
    biases the elevation of near points seen from the sensor origin, which is why a median would not do."""
    points = np.concatenate([s.points for s in scans])
    ring = np.concatenate([s.ring for s in scans])
    distance = np.linalg.norm(points[:, :2], axis=1)
    elevation, height = np.full(scans[0].beams, np.nan), np.full(scans[0].beams, np.nan)
    for k in range(scans[0].beams):
        mine = (ring == k) & (distance > 2)
        d, z = distance[mine], points[mine, 2]
        if len(d) < 20:
            continue
        keep = np.ones(len(d), dtype=bool)
        for _ in range(4):
            slope, height[k] = np.polyfit(d[keep], z[keep], 1)
            residual = z - (slope * d + height[k])
            keep = np.abs(residual) < max(3 * 1.4826 * np.median(np.abs(residual[keep])), 0.02)
        elevation[k] = np.degrees(np.arctan(slope))
    return elevation, height


def ring_missing(scans: list[RingScan]) -> np.ndarray:
    """Share of each ring's returns missing, over the scans (a ring of `columns` returns a scan when complete)."""
    counts = np.sum([np.bincount(s.ring, minlength=s.beams) for s in scans], axis=0)
    return np.clip(1.0 - counts / (len(scans) * scans[0].columns), 0.0, 1.0)


def ground_mask(points: np.ndarray) -> np.ndarray:
    """Points within GROUND_BAND of their GROUND_CELL cell's lowest point, in cells whose lowest point is not far
    above the ground under the sensor (roofs, canopies and walls without their base seen are no ground)."""
    cell = np.floor(points[:, :2] / GROUND_CELL).astype(np.int64)
    _, index = np.unique(cell, axis=0, return_inverse=True)
    index = index.ravel()
    lowest = np.full(index.max() + 1, np.inf)
    np.minimum.at(lowest, index, points[:, 2])
    near = np.linalg.norm(points[:, :2], axis=1) < 10
    floor = np.percentile(points[near, 2], 5) if near.sum() > 100 else np.percentile(points[:, 2], 5)
    return (points[:, 2] - lowest[index] < GROUND_BAND) & (lowest[index] < floor + 1.5)


def ground_noise_cm(points: np.ndarray, ring: np.ndarray) -> tuple[float, float]:
    """Median over ground cells (NOISE_RANGE from the sensor, 30+ points) of the RMS distance to the cell's
    least-squares plane, in cm: all points, and with each ring's mean offset in the cell removed (the noise
    along one laser, without the lasers' disagreement)."""
    ground = ground_mask(points)
    r = np.linalg.norm(points[:, :2], axis=1)
    chosen = ground & (r > NOISE_RANGE[0]) & (r < NOISE_RANGE[1])
    xyz, rings = points[chosen, :3], ring[chosen]
    _, cell = np.unique(np.floor(xyz[:, :2] / GROUND_CELL).astype(np.int64), axis=0, return_inverse=True)
    cell = cell.ravel()
    total, within = [], []
    for c in np.unique(cell):
        mine = cell == c
        if mine.sum() < 30:
            continue
        centred = xyz[mine] - xyz[mine].mean(0)
        normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
        residual = centred @ normal
        total.append(np.sqrt(np.mean(residual**2)))
        own = rings[mine]
        means = np.bincount(own, residual) / np.maximum(np.bincount(own), 1)
        within.append(np.sqrt(np.mean((residual - means[own]) ** 2)))
    return (100 * float(np.median(total)), 100 * float(np.median(within))) if total else (np.nan, np.nan)


def classify(points: np.ndarray) -> dict[str, float]:
    """Rough geometric classes as shares of occupied CLASS_VOXEL voxels: ground (ground_mask); vegetation
    (above the ground, scattered: the smallest eigenvalue of the 0.6 m neighbourhood is over 8 % of the sum);
    cars (clusters of the rest under 2.5 m above the ground, 2.5-6 m long, 1.2-2.6 m wide, 1-2.3 m high); other."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[:, :3].astype(np.float64)))
    xyz = np.asarray(cloud.voxel_down_sample(CLASS_VOXEL).points)
    ground = ground_mask(xyz)
    cell = np.floor(xyz[:, :2] / GROUND_CELL).astype(np.int64)
    _, index = np.unique(cell, axis=0, return_inverse=True)
    index = index.ravel()
    lowest = np.full(index.max() + 1, np.inf)
    np.minimum.at(lowest, index, xyz[:, 2])
    height = xyz[:, 2] - lowest[index]
    voxels = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    voxels.estimate_covariances(o3d.geometry.KDTreeSearchParamHybrid(radius=0.6, max_nn=30))
    eigen = np.linalg.eigvalsh(np.asarray(voxels.covariances))  # ascending
    scattered = eigen[:, 0] / np.maximum(eigen.sum(1), 1e-12) > 0.08
    vegetation = ~ground & scattered & (height > 0.3)
    car = np.zeros(len(xyz), dtype=bool)
    low = np.flatnonzero(~ground & ~vegetation & (height < 2.5))
    if len(low):
        objects = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[low]))
        labels = np.asarray(objects.cluster_dbscan(eps=0.5, min_points=8))
        for label in range(labels.max() + 1):
            mine = low[labels == label]
            plan = xyz[mine, :2] - xyz[mine, :2].mean(0)
            extent = np.sort(np.ptp(plan @ np.linalg.svd(plan, full_matrices=False)[2].T, axis=0))[::-1]
            if 2.5 <= extent[0] <= 6.0 and 1.2 <= extent[1] <= 2.6 and 1.0 <= height[mine].max() <= 2.3:
                car[mine] = True
    n = len(xyz)
    return {
        "ground": float(ground.sum() / n),
        "vegetation": float(vegetation.sum() / n),
        "car": float(car.sum() / n),
        "other": float((~ground & ~vegetation & ~car).sum() / n),
    }


def sensor_height(scans: list[RingScan]) -> float:
    """Height of the sensor above the ground 4-10 m around it (median of the ground points there)."""
    heights = []
    for s in scans:
        r = np.linalg.norm(s.points[:, :2], axis=1)
        near = s.points[ground_mask(s.points) & (r > 4) & (r < 10)]
        heights.append(-np.median(near[:, 2]))
    return float(np.median(heights))


def statistics(scans: list[RingScan], box: float | None = None) -> dict:
    """The comparison's numbers for one set of scans; `box` keeps only points within +-box m in x and y (the
    real HDL-64E scans are cropped so), for the synthetic scans compared with them."""
    if box is not None:
        scans = [
            RingScan(s.points[mask], s.ring[mask], s.beams, s.columns)
            for s in scans
            for mask in [np.all(np.abs(s.points[:, :2]) < box, axis=1)]
        ]
    elevation, origin = ring_cones(scans)
    missing = ring_missing(scans)
    noise = np.array([ground_noise_cm(s.points, s.ring) for s in scans])
    intensity = np.concatenate([s.points[:, 3] for s in scans])
    classes = [classify(s.points) for s in scans]
    height = sensor_height(scans)
    ground_range = np.where(elevation < 0, height / np.tan(np.radians(-np.minimum(elevation, -1e-3))), np.inf)
    bands = {
        "up (sky)": elevation >= 0,
        "ground < 10 m": ground_range < 10,
        "ground 10-30 m": (ground_range >= 10) & (ground_range < 30),
        "ground > 30 m": (elevation < 0) & (ground_range >= 30),
    }
    return {
        "scans": len(scans),
        "sensor_height_m": height,
        "points_per_scan": float(np.mean([len(s.points) for s in scans])),
        "beams": int(scans[0].beams),
        "columns": int(scans[0].columns),
        "elevation_deg": elevation.tolist(),
        "ring_origin_m": origin.tolist(),
        "elevation_range_deg": [float(np.nanmax(elevation)), float(np.nanmin(elevation))],
        "elevation_step_deg": float(np.nanmedian(-np.diff(elevation))),
        "missing_per_ring": missing.tolist(),
        "missing": float(missing.mean()),
        "missing_by_band": {name: float(missing[m].mean()) if m.any() else None for name, m in bands.items()},
        "ground_noise_cm": float(np.nanmedian(noise[:, 0])),
        "ground_noise_within_ring_cm": float(np.nanmedian(noise[:, 1])),
        "intensity": None
        if np.all(np.isnan(intensity))
        else {
            "quantiles": np.percentile(intensity, [5, 25, 50, 75, 95]).tolist(),
            "zero": float(np.mean(intensity < 0.5 / 255)),
        },
        "classes": {name: float(np.mean([c[name] for c in classes])) for name in classes[0]},
    }
