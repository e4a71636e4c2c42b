"""Triangle-soup builder with per-triangle material and reflectance, and the primitive shapes.

Shapes are made in a local frame (z up, base on z=0 where it matters) and placed by a 4x4
`T_world_local`. Triangles need no shared vertices or consistent winding: Open3D's
RaycastingScene hits both faces, so a quad is just two triangles.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from predator_ros.data.synthetic.materials import MATERIAL_ID, MATERIALS
from predator_ros.geometry.transforms import transform_points

QUAD_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3]])


class MeshBuilder:
    """Collects shapes; `build()` returns vertices (V,3) float32, triangles (T,3) uint32, and per
    triangle the material id (uint8) and base reflectance (float32)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._vertex_count = 0

    def instance_reflectance(self, material: str) -> float:
        low, high = MATERIALS[MATERIAL_ID[material]].reflectance
        return float(self.rng.uniform(low, high))

    def add(
        self,
        vertices: np.ndarray,
        triangles: np.ndarray,
        material: str | np.ndarray,
        T_world_local: np.ndarray | None = None,
        reflectance: float | np.ndarray | None = None,
    ) -> None:
        """Add a shape of one material (a name), or of per-triangle material ids with per-triangle
        reflectance (terrain); reflectance defaults to one draw from the material's range."""
        vertices = np.asarray(vertices, dtype=np.float64)
        if T_world_local is not None:
            vertices = transform_points(T_world_local, vertices)
        if reflectance is None:
            reflectance = self.instance_reflectance(material)
        # Small per-triangle jitter: real surfaces are not uniformly bright.
        per_triangle = np.broadcast_to(reflectance, (len(triangles),)) + self.rng.normal(0, 0.015, len(triangles))
        ids = np.full(len(triangles), MATERIAL_ID[material], np.uint8) if isinstance(material, str) else material
        self._parts.append(
            (
                vertices,
                np.asarray(triangles) + self._vertex_count,
                np.asarray(ids, np.uint8),
                np.clip(per_triangle, 0.0, 1.0),
            )
        )
        self._vertex_count += len(vertices)

    @property
    def triangle_count(self) -> int:
        return sum(len(p[1]) for p in self._parts)

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        vertices = np.concatenate([p[0] for p in self._parts]).astype(np.float32)
        triangles = np.concatenate([p[1] for p in self._parts]).astype(np.uint32)
        material = np.concatenate([p[2] for p in self._parts])
        reflectance = np.concatenate([p[3] for p in self._parts]).astype(np.float32)
        return vertices, triangles, material, reflectance


def hexahedron(bottom, top, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """Six-faced solid between an axis-aligned bottom rectangle (x0, x1, y0, y1) at z0 and a top one at
    z1: a box when they are equal, a frustum (car cabin, tapered chimney) when the top is smaller."""
    bx0, bx1, by0, by1 = bottom
    tx0, tx1, ty0, ty1 = top
    v = np.array(
        [
            [bx0, by0, z0],
            [bx1, by0, z0],
            [bx1, by1, z0],
            [bx0, by1, z0],
            [tx0, ty0, z1],
            [tx1, ty0, z1],
            [tx1, ty1, z1],
            [tx0, ty1, z1],
        ],
        dtype=float,
    )
    faces = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
    return v, np.concatenate([f[QUAD_TRIANGLES] for f in faces])


def box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box between corners lo and hi (local frame)."""
    rect = (lo[0], hi[0], lo[1], hi[1])
    return hexahedron(rect, rect, lo[2], hi[2])


def merge(shapes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """One mesh from several (vertices, triangles) pairs, so one builder.add places them all."""
    offsets = np.cumsum([0] + [len(v) for v, _ in shapes[:-1]])
    return (np.concatenate([v for v, _ in shapes]), np.concatenate([t + o for (_, t), o in zip(shapes, offsets)]))


def quads(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Many planar quads (Q, 4, 3), corners in order, as one mesh."""
    corners = np.asarray(corners, dtype=float).reshape(-1, 4, 3)
    triangles = QUAD_TRIANGLES[None] + 4 * np.arange(len(corners))[:, None, None]
    return corners.reshape(-1, 3), triangles.reshape(-1, 3)


def cylinder(
    radius_bottom: float, radius_top: float, z0: float, z1: float, sides: int = 8, capped: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Vertical (truncated) cone/cylinder around the z axis; radius_top 0 makes a cone."""
    angle = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([np.cos(angle), np.sin(angle)], 1)
    bottom = np.column_stack([ring * radius_bottom, np.full(sides, z0)])
    top = np.column_stack([ring * radius_top, np.full(sides, z1)])
    centres = np.array([[0, 0, z0], [0, 0, z1]])
    v = np.concatenate([bottom, top, centres])
    i = np.arange(sides)
    j = (i + 1) % sides
    tris = [np.stack([i, j, sides + j], 1), np.stack([i, sides + j, sides + i], 1)]
    if capped:
        tris += [
            np.stack([i, j, np.full(sides, 2 * sides)], 1),
            np.stack([sides + i, sides + j, np.full(sides, 2 * sides + 1)], 1),
        ]
    return v, np.concatenate(tris)


@lru_cache(maxsize=1)
def _unit_icosphere() -> tuple[np.ndarray, np.ndarray]:
    """Icosahedron subdivided once (42 vertices, 80 triangles) on the unit sphere."""
    t = (1 + 5**0.5) / 2
    v = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        dtype=float,
    )
    f = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ]
    )
    vertices = list(v)
    midpoint = {}

    def mid(a, b):
        key = (min(a, b), max(a, b))
        if key not in midpoint:
            midpoint[key] = len(vertices)
            vertices.append((v[a] + v[b]) / 2)
        return midpoint[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
    vertices = np.array(vertices)
    return vertices / np.linalg.norm(vertices, axis=1, keepdims=True), np.array(faces)


def blob(rng: np.random.Generator, radii, bumpiness: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Lumpy ellipsoid (radii along x, y, z) centred at the origin: an icosphere with a random,
    smooth radial perturbation so no two bushes or canopy lobes are alike."""
    v, f = _unit_icosphere()
    waves = rng.normal(size=(3, 3))
    phase = rng.uniform(0, 2 * np.pi, 3)
    scale = 1 + bumpiness * np.tanh(np.sin(v @ waves.T * 2.0 + phase).sum(1) / 1.5)
    return v * scale[:, None] * np.asarray(radii, dtype=float), f.copy()


def gable_roof(length: float, width: float, height: float, z0: float) -> tuple[np.ndarray, np.ndarray]:
    """Pitched roof over [-l/2, l/2] x [-w/2, w/2], ridge along x at z0 + height."""
    hl, hw = length / 2, width / 2
    v = np.array(
        [[-hl, -hw, z0], [hl, -hw, z0], [hl, hw, z0], [-hl, hw, z0], [-hl, 0, z0 + height], [hl, 0, z0 + height]],
        dtype=float,
    )
    f = np.array([[0, 1, 5], [0, 5, 4], [3, 2, 5], [3, 5, 4], [0, 4, 3], [1, 5, 2]])
    return v, f


def pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """Translation plus heading: a cheap special case of from_xyz_rpy for the many placements."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=float)


def moved(shape: tuple[np.ndarray, np.ndarray], T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A shape with its vertices mapped by a 4x4 transform (to assemble parts before one add)."""
    return transform_points(T, shape[0]), shape[1]
