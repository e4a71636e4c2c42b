"""A synthetic world: road network, terrain and objects as one triangle mesh, ray-cast with Open3D."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from predator_ros.data.synthetic.layout import populate
from predator_ros.data.synthetic.mesh import MeshBuilder
from predator_ros.data.synthetic.roads import RoadNetwork, make_road_network
from predator_ros.data.synthetic.styles import STYLES, StyleConfig
from predator_ros.data.synthetic.terrain import Terrain, make_terrain

WORLD_MARGIN = 90.0  # metres of terrain and objects beyond the outermost roads


@dataclass
class World:
    seed: int
    style: str
    network: RoadNetwork
    terrain: Terrain
    vertices: np.ndarray  # (V, 3) float32
    triangles: np.ndarray  # (T, 3) uint32
    material: np.ndarray  # (T,) uint8 material id per triangle
    reflectance: np.ndarray  # (T,) float32 base reflectance per triangle
    _scene: object = field(default=None, repr=False)

    def scene(self):
        """Open3D RaycastingScene of the whole world, built once (about 1 s per 3M triangles)."""
        if self._scene is None:
            import open3d as o3d

            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(o3d.core.Tensor(self.vertices), o3d.core.Tensor(self.triangles))
            self._scene = scene
        return self._scene


def style_config(style: str | StyleConfig) -> StyleConfig:
    """A style by name (see `STYLES`) or a StyleConfig as it is (e.g. `replace(STYLES["grid"], cells=(2, 2))`)."""
    if isinstance(style, StyleConfig):
        return style
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; choose one of {sorted(STYLES)}")
    return STYLES[style]


def build_world(seed: int, style: str | StyleConfig = "grid") -> World:
    """Deterministic world for (seed, style)."""
    config = style_config(style)
    rng = np.random.default_rng([seed, 0x57A1])
    cells = tuple(int(rng.integers(config.cells[0], config.cells[1] + 1)) for _ in range(2))
    network = make_road_network(
        rng,
        cells,
        config.block,
        config.jitter,
        config.curvature,
        config.drop_fraction,
        config.lanes,
        config.lane_weights,
        config.parking_probability,
    )
    terrain = make_terrain(rng, network, config, WORLD_MARGIN)
    builder = MeshBuilder(rng)
    populate(builder, rng, config, network, terrain)
    terrain.add_mesh(builder, rng)
    return World(seed, config.name, network, terrain, *builder.build())
