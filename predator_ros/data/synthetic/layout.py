"""Populating a world: buildings (and yards, parking lots) along the streets, street furniture,
parked cars, lane paint, then trees, bushes and containers in the free ground left over.

Everything is placed in a road-aligned frame (arc length s, side, lateral offset) and claims its
footprint in the terrain's label grid, so nothing overlaps and every instance has its own size.
"""

from __future__ import annotations

import numpy as np

from predator_ros.data.synthetic import objects
from predator_ros.data.synthetic.buildings import building
from predator_ros.data.synthetic.mesh import MeshBuilder, pose, quads
from predator_ros.data.synthetic.roads import Road, RoadNetwork, polyline_frames
from predator_ros.data.synthetic.styles import StyleConfig
from predator_ros.data.synthetic.terrain import FREE, ROAD, SIDEWALK, Terrain

INTERSECTION_CLEARANCE = 12.0  # metres kept free of parked cars and paint at each road end


class Street:
    """Road-aligned placement: world xy and heading at (arc length s, lateral offset, side)."""

    def __init__(self, road: Road):
        self.road = road
        self.s, self.tangent, self.normal = polyline_frames(road.points)
        self.length = self.s[-1]

    def point(self, s: float, offset: float) -> np.ndarray:
        """xy at arc length s, `offset` metres to the left (negative: right)."""
        p = np.array([np.interp(s, self.s, self.road.points[:, d]) for d in range(2)])
        n = np.array([np.interp(s, self.s, self.normal[:, d]) for d in range(2)])
        return p + offset * n / np.linalg.norm(n)

    def heading(self, s: float) -> float:
        t = [np.interp(s, self.s, self.tangent[:, d]) for d in range(2)]
        return float(np.arctan2(t[1], t[0]))


def _pose(terrain: Terrain, xy: np.ndarray, yaw: float, z: float | None = None) -> np.ndarray:
    return pose(xy[0], xy[1], float(terrain.height(xy)) if z is None else z, yaw)


def _facing_road(street: Street, s: float, side: int) -> float:
    """Yaw whose local -y points at the road from `side` (+1 left, -1 right)."""
    return street.heading(s) + (0.0 if side > 0 else np.pi)


def _place_buildings(builder, rng, style: StyleConfig, terrain: Terrain, street: Street, side: int) -> None:
    edge = street.road.half_width + terrain.sidewalk
    for row in range(style.rows):
        s = rng.uniform(0, 8)
        row_offset = row * (style.depth[1] + rng.uniform(3, 8))
        while s < street.length:
            length, depth = rng.uniform(*style.frontage), rng.uniform(*style.depth)
            setback = rng.uniform(*style.setback) + row_offset
            offset = edge + setback + 0.3 + depth / 2  # 0.3: clear of the last sidewalk cells
            centre = street.point(s + length / 2, side * offset)
            yaw = _facing_road(street, s + length / 2, side)
            if rng.random() < style.parking_lot_probability and row == 0:
                if _parking_lot(builder, rng, terrain, centre, yaw, length, depth + 4):
                    s += length + rng.uniform(*style.gap)
                    continue
            if rng.random() < style.building_probability and terrain.claim(centre, yaw, length, depth):
                c, s_ = np.cos(yaw), np.sin(yaw)
                local = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]]) * [length / 2, depth / 2]
                corners = centre + local @ np.array([[c, s_], [-s_, c]])
                z = float(terrain.height(corners).min())
                building(
                    builder,
                    rng,
                    _pose(terrain, centre, yaw, z),
                    length,
                    depth,
                    int(rng.integers(style.floors[0], style.floors[1] + 1)),
                    rng.random() < style.gable_probability,
                    rng.random() < style.storefront_probability,
                    style.balcony_probability,
                    rng.random() < style.window_probability,
                )
                if style.yards:
                    _yard(builder, rng, terrain, street, side, s, length, edge, setback, depth)
                gap = 0.0 if rng.random() < style.zero_gap_probability else rng.uniform(*style.gap)
                s += length + gap
            else:
                s += rng.uniform(2, 6)


def _yard(
    builder,
    rng,
    terrain: Terrain,
    street: Street,
    side: int,
    s: float,
    length: float,
    edge: float,
    setback: float,
    depth: float,
) -> None:
    """Front fence or hedge with a driveway gap, a paved driveway with maybe a car, a side fence."""
    drive_s = s + (length - 2.0 if rng.random() < 0.5 else 2.0)
    front = edge + 0.5
    if setback > 3.5:
        drive_centre = street.point(drive_s, side * (edge + setback / 2))
        drive_yaw = _facing_road(street, drive_s, side) + np.pi / 2
        terrain.pave(drive_centre, drive_yaw, setback, 3.0, "concrete")
        if rng.random() < 0.6 and terrain.claim(drive_centre, drive_yaw, 5.0, 2.2):
            objects.vehicle(builder, rng, _pose(terrain, drive_centre, drive_yaw + rng.choice([0, np.pi])))
    kind = rng.choice(["hedge", "chainlink", "wooden", "wall", "none"], p=[0.3, 0.15, 0.25, 0.15, 0.15])
    if kind == "none":
        return
    for a, b in ((s - 1.0, drive_s - 2.0), (drive_s + 2.0, s + length + 1.0)):
        if b - a < 1.5:
            continue
        start, end = street.point(a, side * front), street.point(b, side * front)
        centre, yaw = (start + end) / 2, float(np.arctan2(*(end - start)[::-1]))
        if not terrain.claim(centre, yaw, float(np.linalg.norm(end - start)), 0.5):
            continue
        if kind == "hedge":
            objects.hedge(builder, rng, _pose(terrain, start, yaw), float(np.linalg.norm(end - start)))
        else:
            objects.boundary(builder, rng, terrain, start, end, str(kind))
    if rng.random() < 0.5:  # side fence to the neighbour
        start, end = street.point(s - 2.0, side * front), street.point(s - 2.0, side * (edge + setback + depth))
        if terrain.claim(
            (start + end) / 2, float(np.arctan2(*(end - start)[::-1])), float(np.linalg.norm(end - start)), 0.4
        ):
            objects.boundary(builder, rng, terrain, start, end, "wooden" if kind == "hedge" else str(kind))


def _parking_lot(builder, rng, terrain: Terrain, centre: np.ndarray, yaw: float, length: float, depth: float) -> bool:
    """Paved lot with painted stalls, rows of cars at random fill, and lamp posts."""
    if not terrain.claim(centre, yaw, length, depth):
        return False
    terrain.pave(centre, yaw, length, depth, "asphalt")
    T_lot = _pose(terrain, centre, yaw)
    fill = rng.uniform(0.3, 0.9)
    paint = []
    for y in np.arange(-depth / 2 + 2.6, depth / 2 - 2.5, 7.5):
        for x in np.arange(-length / 2 + 1.5, length / 2 - 1.5, 2.6):
            paint.append(
                [
                    [x - 1.3, y - 2.5, 0.02],
                    [x - 1.24, y - 2.5, 0.02],
                    [x - 1.24, y + 2.5, 0.02],
                    [x - 1.3, y + 2.5, 0.02],
                ]
            )
            if rng.random() < fill:
                car_yaw = np.pi / 2 + rng.choice([0, np.pi]) + rng.normal(0, 0.04)
                objects.vehicle(builder, rng, T_lot @ pose(x + rng.normal(0, 0.15), y, 0, car_yaw))
    if paint:
        builder.add(*quads(paint), "paint", T_lot)
    for corner in ((-1, -1), (1, 1)):
        objects.streetlight(builder, rng, T_lot @ pose(corner[0] * length / 2 * 0.9, corner[1] * depth / 2 * 0.9, 0))
    return True


def _furniture(builder, rng, style: StyleConfig, terrain: Terrain, street: Street, side: int) -> None:
    """Street lights, street trees, clutter, signs, utility poles and field fences along one side."""
    hw, walk = street.road.half_width, terrain.sidewalk

    def along(spacing):
        return np.arange(rng.uniform(0, spacing[0]), street.length, rng.uniform(*spacing))

    def put(s, offset, size, allowed):
        xy = street.point(s, side * offset)
        yaw = _facing_road(street, s, side)
        return (xy, yaw) if terrain.claim(xy, yaw, size, size, allowed) else None

    on_walk = SIDEWALK
    for s in along(style.streetlight_spacing):
        if spot := put(s, hw + 0.5, 0.6, on_walk):
            objects.streetlight(builder, rng, _pose(terrain, *spot) @ pose(0, 0, 0, np.pi))
    tree_offset = hw + walk * 0.65 if walk >= 2.5 else hw + walk + rng.uniform(1.0, 6.0)
    for s in along(style.street_tree_spacing):
        if rng.random() < style.street_tree_probability:
            if spot := put(s, tree_offset, 1.0, on_walk if walk >= 2.5 else FREE):
                objects.tree(builder, rng, _pose(terrain, *spot), rng.uniform(0.7, 1.1), clearance=3.2)
    for _ in range(rng.poisson(style.clutter_per_100m * street.length / 100)):
        if walk >= 1.5 and (
            spot := put(rng.uniform(0, street.length), hw + rng.uniform(0.6, walk - 0.4), 1.2, on_walk)
        ):
            objects.clutter(builder, rng, _pose(terrain, *spot))
    for s in (rng.uniform(8, 18), street.length - rng.uniform(8, 18)):
        if rng.random() < 0.5 and (spot := put(s, hw + 0.4, 0.5, on_walk)):
            objects.sign(builder, rng, _pose(terrain, spot[0], spot[1] + np.pi / 2))
    if street.road.lanes >= 4 and style.name in ("grid", "campus") and (spot := put(4.0, hw + 0.6, 0.6, on_walk)):
        objects.traffic_light(builder, rng, _pose(terrain, spot[0], spot[1] + np.pi))
    if style.utility_poles and side < 0:
        for s in along((35.0, 55.0)):
            if spot := put(s, hw + rng.uniform(3.5, 5.0), 0.6, FREE):
                objects.utility_pole(builder, rng, _pose(terrain, *spot))
    if style.field_fences:
        offset = hw + walk + (rng.uniform(4, 12) if style.name == "rural" else 0.6)
        kind = "posts" if style.name == "rural" else "chainlink"
        for s in np.arange(INTERSECTION_CLEARANCE, street.length - INTERSECTION_CLEARANCE, 8.0):
            start, end = street.point(s, side * offset), street.point(s + 8.0, side * offset)
            if rng.random() < 0.8 and terrain.claim((start + end) / 2, street.heading(s + 4), 8.0, 0.4):
                objects.boundary(builder, rng, terrain, start, end, kind)


def _parked_cars(builder, rng, style: StyleConfig, terrain: Terrain, street: Street, side: int) -> None:
    if not street.road.parking:
        return
    offset = street.road.half_width - 1.1
    s = INTERSECTION_CLEARANCE + rng.uniform(0, 4)
    while s < street.length - INTERSECTION_CLEARANCE:
        if rng.random() < style.parked_fill:
            xy = street.point(s, side * offset + rng.normal(0, 0.1))
            yaw = street.heading(s) + (np.pi if side > 0 else 0.0) + rng.normal(0, 0.03)
            if terrain.claim(xy, yaw, 4.6, 1.8, ROAD):
                objects.vehicle(builder, rng, _pose(terrain, xy, yaw))
        s += rng.uniform(5.5, 8.0)


def _paint_strip(terrain: Terrain, street: Street, s0: float, s1: float, offset: float, width: float) -> list:
    s = np.linspace(s0, s1, max(2, int((s1 - s0) / 1.0) + 1))
    left = np.array([street.point(t, offset + width / 2) for t in s])
    right = np.array([street.point(t, offset - width / 2) for t in s])
    zl, zr = terrain.height(left) + 0.02, terrain.height(right) + 0.02
    return [
        [[*left[k], zl[k]], [*left[k + 1], zl[k + 1]], [*right[k + 1], zr[k + 1]], [*right[k], zr[k]]]
        for k in range(len(s) - 1)
    ]


def _lane_paint(builder, rng, style: StyleConfig, terrain: Terrain, street: Street) -> None:
    """Dashed centre or lane lines, double centre lines, edge lines and zebra crossings."""
    road, c = street.road, INTERSECTION_CLEARANCE
    s0, s1 = c, street.length - c
    if s1 <= s0:
        return
    strips = []
    dash, gap = rng.uniform(2.5, 4.0), rng.uniform(4.0, 8.0)
    dashes = [(a, min(a + dash, s1)) for a in np.arange(s0, s1, dash + gap)]
    if road.lanes == 2 and rng.random() < 0.85:
        strips += [_paint_strip(terrain, street, a, b, 0.0, 0.12) for a, b in dashes]
    if road.lanes == 4:
        strips += [_paint_strip(terrain, street, s0, s1, o, 0.12) for o in (-0.15, 0.15)]
        strips += [
            _paint_strip(terrain, street, a, b, o, 0.12) for a, b in dashes for o in (-road.lane_width, road.lane_width)
        ]
    if rng.random() < 0.6:
        edge = road.lanes * road.lane_width / 2 - 0.15
        strips += [_paint_strip(terrain, street, s0, s1, o, 0.15) for o in (-edge, edge)]
    if style.name in ("grid", "campus"):
        for s in (c - 4.0, street.length - c + 1.0):
            if rng.random() < 0.5:
                strips += [
                    _paint_strip(terrain, street, s, s + 3.0, o, 0.5)
                    for o in np.arange(-road.half_width + 0.5, road.half_width - 0.4, 1.0)
                ]
    if strips:
        builder.add(*quads([q for strip in strips for q in strip]), "paint")


def _fill(builder, rng, style: StyleConfig, terrain: Terrain) -> None:
    """Trees, bushes and container stacks in the free ground, clustered by a random density field."""
    lo, hi = terrain.extent
    area = float(np.prod(hi - lo))
    candidates = rng.uniform(lo, hi, (int(area * style.tree_density / 100), 2))
    centres = rng.uniform(lo, hi, (6, 2))  # groves: more trees near a few centres
    for xy in candidates:
        grove = np.exp(-np.min(np.linalg.norm(centres - xy, axis=1)) / 80.0)
        if rng.random() > 0.35 + 0.65 * grove:
            continue
        if style.containers and rng.random() < 0.25:
            yaw = rng.uniform(0, np.pi)
            if terrain.claim(xy, yaw, 13.0, 3.0):
                objects.container_stack(builder, rng, _pose(terrain, xy, yaw))
            continue
        if not terrain.claim(xy, 0.0, 3.5, 3.5):
            continue
        T = _pose(terrain, xy, rng.uniform(0, 2 * np.pi))
        kind = rng.random()
        if kind < 0.25:
            objects.bush(builder, rng, T)
        elif kind < 0.25 + 0.75 * style.conifer_fraction:
            objects.conifer(builder, rng, T, rng.uniform(0.6, 1.2))
        else:
            objects.tree(builder, rng, T, rng.uniform(0.7, 1.3))


def populate(
    builder: MeshBuilder, rng: np.random.Generator, style: StyleConfig, network: RoadNetwork, terrain: Terrain
) -> None:
    streets = [Street(road) for road in network.roads]
    for street in streets:
        for side in (1, -1):
            _parked_cars(builder, rng, style, terrain, street, side)
            _furniture(builder, rng, style, terrain, street, side)
    for street in streets:
        for side in (1, -1):
            _place_buildings(builder, rng, style, terrain, street, side)
    for street in streets:
        _lane_paint(builder, rng, style, terrain, street)
    _fill(builder, rng, style, terrain)
