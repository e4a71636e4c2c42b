"""Surface materials: base reflectance range and how the LiDAR interacts with them.

Reflectance ranges are rough KITTI-like values (road ~0.1, lane paint and retro-reflective signs
~0.8-1). `pass_probability` models porous or transparent surfaces (foliage, glass, chain-link
fences): a ray hitting them continues with that probability and may return from behind.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    name: str
    reflectance: tuple[float, float]  # per-instance base value drawn uniformly in this range
    pass_probability: float = 0.0
    extra_noise: float = 0.0  # metres of range noise on top of the sensor's (leaves, grass blades)


MATERIALS = (
    Material("asphalt", (0.10, 0.22)),
    Material("concrete", (0.20, 0.38)),
    Material("grass", (0.28, 0.48), extra_noise=0.03),
    Material("dirt", (0.15, 0.30), extra_noise=0.01),
    Material("paint", (0.60, 0.90)),
    Material("plaster", (0.20, 0.60)),
    Material("brick", (0.12, 0.32)),
    Material("glass", (0.02, 0.10), pass_probability=0.6),
    Material("car_paint", (0.10, 0.70)),
    Material("rubber", (0.02, 0.06)),
    Material("wood", (0.15, 0.32)),
    Material("foliage", (0.30, 0.55), pass_probability=0.45, extra_noise=0.06),
    Material("fence_mesh", (0.30, 0.50), pass_probability=0.7),
    Material("retroreflector", (0.85, 0.99)),
    Material("roof", (0.08, 0.40)),
    Material("metal", (0.30, 0.60)),
)

MATERIAL_ID = {m.name: i for i, m in enumerate(MATERIALS)}
