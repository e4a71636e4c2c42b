"""Ground: a height field with hills, slope, roughness, road camber, curbs (or shoulder and ditch),
per-cell material, and an occupancy label grid the layout uses to keep objects apart."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.data.synthetic.materials import MATERIAL_ID, MATERIALS
from predator_ros.data.synthetic.mesh import MeshBuilder
from predator_ros.data.synthetic.roads import RoadNetwork
from predator_ros.data.synthetic.styles import StyleConfig

FREE, ROAD, SIDEWALK, TAKEN = 0, 1, 2, 3
FAR = 25.0  # metres from a centre line beyond which terrain is plain ground
COARSE_BLOCK = 4  # far from roads, 4x4 cells become one quad: rough ground needs no curb-sharp grid


def _waves(
    rng: np.random.Generator,
    x: np.ndarray,
    y: np.ndarray,
    count: int,
    wavelength: tuple[float, float],
    amplitude: float,
) -> np.ndarray:
    """Sum of random plane waves: smooth noise with a controlled scale, cheap and seedable."""
    out = np.zeros_like(x)
    for _ in range(count):
        k = 2 * np.pi / rng.uniform(*wavelength)
        angle = rng.uniform(0, 2 * np.pi)
        out += np.sin(k * (np.cos(angle) * x + np.sin(angle) * y) + rng.uniform(0, 2 * np.pi))
    return out * amplitude / np.sqrt(count)


@dataclass
class Terrain:
    origin: np.ndarray  # (2,) xy of vertex [0, 0]
    resolution: float
    heights: np.ndarray  # (nx, ny) vertex heights, index [i, j] at origin + (i, j) * resolution
    base: np.ndarray  # (nx, ny) smooth heights without roughness (for paving)
    material: np.ndarray  # (nx, ny) material ids
    label: np.ndarray  # (nx, ny) FREE / ROAD / SIDEWALK / TAKEN
    curb: float
    sidewalk: float  # width (m) of the sidewalk (or shoulder) beyond each road edge
    shift: np.ndarray  # (nx, ny, 2) horizontal vertex moves that make curb faces vertical

    @property
    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        return self.origin, self.origin + (np.array(self.heights.shape) - 1) * self.resolution

    def index(self, xy: np.ndarray) -> np.ndarray:
        """Nearest vertex index (..., 2), clipped to the grid."""
        ij = np.rint((np.asarray(xy) - self.origin) / self.resolution).astype(int)
        return np.clip(ij, 0, np.array(self.heights.shape) - 1)

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear ground height at xy (..., 2)."""
        f = (np.asarray(xy, dtype=float) - self.origin) / self.resolution
        f = np.clip(f, 0, np.array(self.heights.shape) - 1.001)
        i, j = np.floor(f[..., 0]).astype(int), np.floor(f[..., 1]).astype(int)
        u, v = f[..., 0] - i, f[..., 1] - j
        h = self.heights
        return (
            h[i, j] * (1 - u) * (1 - v)
            + h[i + 1, j] * u * (1 - v)
            + h[i, j + 1] * (1 - u) * v
            + h[i + 1, j + 1] * u * v
        )

    def rect_cells(self, centre: np.ndarray, yaw: float, length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
        """Grid indices (i, j) of the vertices inside a rotated rectangle (length along yaw)."""
        c, s = np.cos(yaw), np.sin(yaw)
        half = 0.5 * (abs(c) * length + abs(s) * width), 0.5 * (abs(s) * length + abs(c) * width)
        lo = self.index(np.asarray(centre) - half)
        hi = self.index(np.asarray(centre) + half)
        i, j = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
        d = self.origin + np.stack([i, j], -1) * self.resolution - centre
        along, across = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
        inside = (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
        return i[inside], j[inside]

    def claim(self, centre, yaw: float, length: float, width: float, allowed: int = FREE) -> bool:
        """Mark a rectangle TAKEN if it lies inside the grid and all its cells carry label `allowed`."""
        lo, hi = self.extent
        if np.any(np.asarray(centre) - max(length, width) < lo) or np.any(np.asarray(centre) + max(length, width) > hi):
            return False
        i, j = self.rect_cells(centre, yaw, length, width)
        if len(i) == 0 or np.any(self.label[i, j] != allowed):
            return False
        self.label[i, j] = TAKEN
        return True

    def pave(self, centre, yaw: float, length: float, width: float, material: str) -> None:
        """Flatten a rectangle to sidewalk level and give it a material (parking lots, driveways)."""
        i, j = self.rect_cells(centre, yaw, length, width)
        self.heights[i, j] = self.base[i, j] + self.curb
        self.material[i, j] = MATERIAL_ID[material]

    def _triangles(self, nx: int, ny: int) -> np.ndarray:
        """Full-resolution cells near roads and paving; one quad per COARSE_BLOCK^2 cells elsewhere."""
        b = COARSE_BLOCK
        unpaved = np.isin(self.material, [MATERIAL_ID["grass"], MATERIAL_ID["dirt"]])
        plain = unpaved & ((self.label == FREE) | (self.label == TAKEN)) & (self.shift == 0).all(-1)
        bx, by = (nx - 1) // b, (ny - 1) // b
        blocks = plain[: bx * b + 1, : by * b + 1]
        coarse = np.ones((bx, by), dtype=bool)
        for di in range(b + 1):
            for dj in range(b + 1):
                coarse &= blocks[di : di + bx * b : b, dj : dj + by * b : b]
        fine_cell = np.ones((nx - 1, ny - 1), dtype=bool)
        fine_cell[: bx * b, : by * b] = ~np.repeat(np.repeat(coarse, b, 0), b, 1)
        ci, cj = np.nonzero(fine_cell)
        a = ci * ny + cj
        qi, qj = np.nonzero(coarse)
        qa = qi * b * ny + qj * b
        corners = [(a, a + ny, a + ny + 1, a + 1), (qa, qa + b * ny, qa + b * ny + b, qa + b)]
        return np.concatenate(
            [np.concatenate([np.stack([p, q, r], 1), np.stack([p, r, s], 1)]) for p, q, r, s in corners]
        )

    def add_mesh(self, builder: MeshBuilder, rng: np.random.Generator) -> None:
        nx, ny = self.heights.shape
        i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        xy = self.origin + np.stack([i, j], -1) * self.resolution + self.shift
        vertices = np.column_stack([xy.reshape(-1, 2), self.heights.ravel()])
        triangles = self._triangles(nx, ny)
        # One instance value per material for the whole world, plus patchy low-frequency variation.
        base = np.array([rng.uniform(*m.reflectance) for m in MATERIALS])
        patches = _waves(rng, xy[..., 0], xy[..., 1], 6, (6.0, 30.0), 0.03).ravel()
        vertex_reflectance = base[self.material.ravel()] + patches
        builder.add(
            vertices, triangles, self.material.ravel()[triangles[:, 0]], reflectance=vertex_reflectance[triangles[:, 0]]
        )


def make_terrain(rng: np.random.Generator, network: RoadNetwork, style: StyleConfig, margin: float) -> Terrain:
    res = style.terrain_resolution
    origin = network.nodes.min(0) - margin
    shape = np.ceil((network.nodes.max(0) + margin - origin) / res).astype(int) + 1
    i, j = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    x, y = origin[0] + i * res, origin[1] + j * res

    grade_direction = rng.uniform(0, 2 * np.pi)
    grade = rng.uniform(0, style.max_grade) * np.array([np.cos(grade_direction), np.sin(grade_direction)])
    base = grade[0] * x + grade[1] * y + _waves(rng, x, y, 4, (150.0, 500.0), style.hill_amplitude)

    samples, road_of = network.dense_centre_lines()
    half_widths = np.array([r.half_width for r in network.roads])
    grid_xy = np.stack([x, y], -1).reshape(-1, 2)
    # Beyond FAR metres the exact distance does not matter; the bound makes the query cheap there.
    distance, nearest = cKDTree(samples).query(grid_xy, distance_upper_bound=FAR, workers=-1)
    found = np.isfinite(distance)
    nearest = np.minimum(nearest, len(samples) - 1)
    edge = np.where(found, distance - half_widths[road_of[nearest]], FAR).reshape(shape)  # metres beyond the road edge
    away = ((grid_xy - samples[nearest]) / np.maximum(distance, 1e-9)[:, None] * found[:, None]).reshape(*shape, 2)

    sidewalk = rng.uniform(*style.sidewalk)
    label = np.full(shape, FREE, np.uint8)
    label[edge < sidewalk] = SIDEWALK
    label[edge < 0] = ROAD
    material = np.full(shape, MATERIAL_ID[style.ground], np.uint8)
    if style.ground == "dirt":  # dirt with grassy patches
        material[_waves(rng, x, y, 5, (15.0, 60.0), 1.0) > 0.2] = MATERIAL_ID["grass"]
    material[edge < sidewalk] = MATERIAL_ID["concrete"]
    material[edge < 0] = MATERIAL_ID["asphalt"]

    camber = 0.015 * np.clip(-edge, 0, None)
    rough = _waves(rng, x, y, 8, (1.5, 8.0), style.roughness) * np.clip((edge - sidewalk) / 3.0, 0, 1)
    heights = base + camber + rough
    shift = np.zeros((*shape, 2))
    if style.curb > 0:
        heights += style.curb * (edge >= 0)
        # Pull the vertices next to the road edge onto it, so the curb face is (near) vertical.
        near = np.abs(edge) < 0.7 * res
        target = np.where(edge >= 0, 0.02, -0.02)
        shift[near] = (-(edge - target)[..., None] * away)[near]
    else:
        shoulder = (edge >= 0) & (edge < 1.5)
        material[shoulder] = MATERIAL_ID["dirt"]
        ditch = np.clip((edge - 1.5) / 3.0, 0, 1)
        heights -= 0.5 * np.sin(np.pi * ditch) * (ditch < 1)
        label[shoulder] = SIDEWALK
    return Terrain(origin, res, heights, base, material, label, style.curb, sidewalk if style.curb > 0 else 1.5, shift)
