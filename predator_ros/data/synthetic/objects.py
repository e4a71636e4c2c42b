"""Everything but buildings: trees, bushes, hedges, vehicles, poles, signs, street furniture, fences
and walls. Each takes a local frame with its origin on the ground (x forward, z up), and draws its
dimensions from `rng` so that no two instances are identical copies."""

from __future__ import annotations

import numpy as np

from predator_ros.data.synthetic.mesh import MeshBuilder, blob, box, cylinder, hexahedron, merge, moved, pose, quads
from predator_ros.data.synthetic.terrain import Terrain
from predator_ros.geometry.transforms import from_xyz_rpy


def _at(x: float, y: float, z: float, yaw: float = 0.0, roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    return from_xyz_rpy(x, y, z, roll, pitch, yaw) if roll or pitch else pose(x, y, z, yaw)


def tree(
    builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray, scale: float = 1.0, clearance: float = 0.0
) -> float:
    """Deciduous tree: trunk, a few branches and a canopy of lumpy lobes whose lowest point stays above
    `clearance` (street trees overhang lanes above the sensor); returns the canopy radius."""
    trunk_height = rng.uniform(1.6, 3.5) * scale
    radius = rng.uniform(1.5, 4.0) * scale
    trunk_r = rng.uniform(0.1, 0.3) * scale
    centre = max(trunk_height + radius * rng.uniform(0.6, 0.9), clearance + radius)
    wood = [cylinder(trunk_r, trunk_r * 0.6, -0.3, centre, sides=7)]
    for _ in range(int(rng.integers(2, 5))):
        wood.append(
            moved(
                cylinder(trunk_r * 0.4, trunk_r * 0.2, 0, radius * 0.8, sides=5),
                _at(
                    0,
                    0,
                    trunk_height + rng.uniform(0, radius * 0.5),
                    rng.uniform(-np.pi, np.pi),
                    0,
                    rng.uniform(0.5, 1.1),
                ),
            )
        )
    builder.add(*merge(wood), "wood", T)
    lobes = []
    for _ in range(int(rng.integers(4, 10))):
        offset = rng.uniform(-1, 1, 3) * radius * np.array([0.55, 0.55, 0.35])
        r = radius * rng.uniform(0.4, 0.65)
        lobes.append(
            moved(
                blob(rng, (r, r * rng.uniform(0.8, 1.2), r * rng.uniform(0.7, 1.0)), 0.25),
                _at(offset[0], offset[1], centre + offset[2]),
            )
        )
    builder.add(*merge(lobes), "foliage", T)
    return radius


def conifer(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray, scale: float = 1.0) -> float:
    """Spruce-like tree: a trunk and stacked, slightly offset cones; returns the base radius."""
    height = rng.uniform(6.0, 16.0) * scale
    radius = height * rng.uniform(0.18, 0.28)
    builder.add(*cylinder(0.15 * scale, 0.05, -0.3, height * 0.9, sides=6), "wood", T)
    cones, z = [], height * rng.uniform(0.1, 0.25)
    tiers = int(rng.integers(3, 6))
    for k in range(tiers):
        r = radius * (1 - k / (tiers + 0.5))
        top = z + (height - z) * rng.uniform(0.45, 0.6) if k < tiers - 1 else height
        cones.append(
            moved(
                cylinder(r, 0.0, 0, top - z, sides=int(rng.integers(7, 10)), capped=False),
                _at(*rng.normal(0, 0.1, 2), z, rng.uniform(0, np.pi)),
            )
        )
        z += (top - z) * 0.55
    builder.add(*merge(cones), "foliage", T)
    return radius


def bush(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> None:
    parts = []
    for _ in range(int(rng.integers(1, 4))):
        r = rng.uniform(0.4, 1.2)
        parts.append(
            moved(
                blob(rng, (r, r * rng.uniform(0.7, 1.3), r * rng.uniform(0.5, 0.9)), 0.3),
                _at(*rng.uniform(-0.6, 0.6, 2), r * 0.5),
            )
        )
    builder.add(*merge(parts), "foliage", T)


def hedge(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray, length: float) -> None:
    """Hedge along local x from 0 to length: overlapping lumps, trimmed flat-ish."""
    height, width = rng.uniform(0.8, 2.0), rng.uniform(0.6, 1.2)
    parts = [
        moved(blob(rng, (0.7, width / 2, height / 2), 0.12), _at(x, 0, height / 2))
        for x in np.arange(0.4, max(length - 0.3, 0.5), 0.8)
    ]
    builder.add(*merge(parts), "foliage", T)


def vehicle(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray, kind: str | None = None) -> float:
    """Car, SUV, van or truck centred at the origin, facing +x; returns its length."""
    kind = kind or str(rng.choice(["sedan", "hatchback", "suv", "van"], p=[0.4, 0.25, 0.25, 0.1]))
    length, width, belt, roof, cabin_start, cabin_end = {
        "sedan": (rng.uniform(4.3, 4.9), rng.uniform(1.72, 1.85), 0.95, rng.uniform(1.4, 1.5), -0.38, 0.18),
        "hatchback": (rng.uniform(3.6, 4.3), rng.uniform(1.65, 1.8), 0.95, rng.uniform(1.45, 1.55), -0.46, 0.15),
        "suv": (rng.uniform(4.4, 5.0), rng.uniform(1.8, 1.95), 1.05, rng.uniform(1.65, 1.8), -0.45, 0.2),
        "van": (rng.uniform(4.8, 5.6), rng.uniform(1.9, 2.05), 1.05, rng.uniform(1.9, 2.3), -0.48, 0.32),
        "truck": (rng.uniform(7.0, 10.0), rng.uniform(2.3, 2.5), 1.4, rng.uniform(3.0, 3.6), -0.5, 0.3),
    }[kind]
    hl, hw = length / 2, width / 2
    clearance = 0.35 if kind == "truck" else rng.uniform(0.18, 0.3)
    body = [hexahedron((-hl, hl, -hw, hw), (-hl + 0.1, hl - 0.05, -hw + 0.05, hw - 0.05), clearance, belt)]
    cx0, cx1 = cabin_start * length, cabin_end * length
    if kind == "truck":  # cab in front, cargo box behind
        body.append(box((-hl, -hw, belt), (hl * 0.55, hw, roof)))
        cx0, cx1, roof = hl * 0.6, hl - 0.1, roof * 0.8
    slant = 0.0 if kind in ("van", "truck") else 0.35
    cabin = hexahedron(
        (cx0, cx1, -hw + 0.08, hw - 0.08), (cx0 + slant * 0.6, cx1 - slant, -hw + 0.2, hw - 0.2), belt, roof
    )
    top = box((cx0 + slant * 0.6, -hw + 0.2, roof), (cx1 - slant, hw - 0.2, roof + 0.04))
    paint = builder.instance_reflectance("car_paint")
    builder.add(*merge(body + [top]), "car_paint", T, paint)
    builder.add(*cabin, "glass", T)
    wheel_r = rng.uniform(0.3, 0.38) * (1.4 if kind == "truck" else 1.0)
    axle = hl - max(0.8, 0.18 * length)
    wheels = [
        moved(cylinder(wheel_r, wheel_r, -0.11, 0.11, sides=10), _at(x, y, wheel_r, 0, np.pi / 2))
        for x in (-axle, axle)
        for y in (-hw + 0.15, hw - 0.15)
    ]
    builder.add(*merge(wheels), "rubber", T)
    plates = [
        [
            [s * (hl + 0.01), -0.26, 0.45],
            [s * (hl + 0.01), 0.26, 0.45],
            [s * (hl + 0.01), 0.26, 0.57],
            [s * (hl + 0.01), -0.26, 0.57],
        ]
        for s in (-1, 1)
    ]
    builder.add(*quads(plates), "retroreflector", T)
    return length


def streetlight(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> None:
    """Pole with an arm reaching towards +y (the road) and a lamp head."""
    height, arm = rng.uniform(6.0, 10.0), rng.uniform(0.8, 2.5)
    parts = [
        cylinder(rng.uniform(0.09, 0.15), 0.06, -0.3, height, sides=8),
        box((-0.05, 0, height - 0.1), (0.05, arm, height)),
        box((-0.2, arm - 0.3, height - 0.25), (0.2, arm + 0.3, height - 0.05)),
    ]
    builder.add(*merge(parts), "metal", T)


def sign(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> None:
    """Traffic sign facing +x: thin pole and a retro-reflective plate (round, octagonal or square)."""
    height, size = rng.uniform(2.0, 3.0), rng.uniform(0.5, 0.9)
    builder.add(*cylinder(0.04, 0.04, -0.2, height, sides=6), "metal", T)
    sides = int(rng.choice([4, 8, 16]))
    plate = moved(
        cylinder(size / 2, size / 2, -0.01, 0.01, sides=sides), _at(0.05, 0, height + size / 2 - 0.1, 0, 0, np.pi / 2)
    )
    builder.add(*plate, "retroreflector", T)


def utility_pole(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> None:
    height = rng.uniform(8.0, 11.0)
    arm = rng.uniform(1.6, 2.4)
    parts = [
        cylinder(rng.uniform(0.12, 0.18), 0.1, -0.5, height, sides=8),
        box((-0.06, -arm / 2, height - 0.7), (0.06, arm / 2, height - 0.55)),
    ]
    builder.add(*merge(parts), "wood", T)


def traffic_light(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> None:
    """Pole with an overhead arm along +y and signal heads."""
    arm = rng.uniform(3.0, 6.0)
    parts = [
        cylinder(0.12, 0.1, -0.3, 5.8, sides=8),
        box((-0.06, 0, 5.5), (0.06, arm, 5.65)),
        box((-0.2, arm - 0.3, 4.6), (0.2, arm, 5.5)),
        box((-0.2, 0.1, 2.2), (0.15, 0.45, 3.1)),
    ]
    builder.add(*merge(parts), "metal", T)


def clutter(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> None:
    """One piece of street furniture: bin, bench, bollards, hydrant, cabinet, planter or bus shelter."""
    kind = rng.choice(
        ["bin", "bench", "bollards", "hydrant", "cabinet", "planter", "shelter"],
        p=[0.25, 0.2, 0.15, 0.1, 0.15, 0.1, 0.05],
    )
    if kind == "bin":
        s, h = rng.uniform(0.5, 0.8), rng.uniform(0.9, 1.2)
        builder.add(*box((-s / 2, -s / 2, -0.1), (s / 2, s / 2, h)), "car_paint", T)
    elif kind == "bench":
        length = rng.uniform(1.4, 2.2)
        parts = [
            box((-length / 2, -0.25, 0.42), (length / 2, 0.25, 0.48)),
            box((-length / 2, 0.2, 0.5), (length / 2, 0.25, 0.9)),
            box((-length / 2, -0.2, -0.1), (-length / 2 + 0.08, 0.2, 0.42)),
            box((length / 2 - 0.08, -0.2, -0.1), (length / 2, 0.2, 0.42)),
        ]
        builder.add(*merge(parts), "wood", T)
    elif kind == "bollards":
        n, gap = int(rng.integers(2, 6)), rng.uniform(1.2, 1.8)
        builder.add(
            *merge(
                [moved(cylinder(0.1, 0.1, -0.1, rng.uniform(0.8, 1.1), sides=8), _at(k * gap, 0, 0)) for k in range(n)]
            ),
            "metal",
            T,
        )
    elif kind == "hydrant":
        builder.add(
            *merge([cylinder(0.15, 0.15, -0.1, 0.6, sides=8), cylinder(0.17, 0.05, 0.6, 0.8, sides=8)]),
            "car_paint",
            T,
            0.6,
        )
    elif kind == "cabinet":
        sx, sy, h = rng.uniform(0.5, 1.3), rng.uniform(0.3, 0.5), rng.uniform(1.0, 1.6)
        builder.add(*box((-sx / 2, -sy / 2, -0.1), (sx / 2, sy / 2, h)), "metal", T)
    elif kind == "planter":
        s = rng.uniform(0.8, 1.5)
        builder.add(*box((-s / 2, -s / 2, -0.1), (s / 2, s / 2, 0.5)), "concrete", T)
        bush(builder, rng, T @ _at(0, 0, 0.5))
    else:
        length, depth, h = rng.uniform(3.0, 5.0), 1.5, 2.4
        builder.add(
            *quads(
                [
                    [[-length / 2, depth, 0], [length / 2, depth, 0], [length / 2, depth, h], [-length / 2, depth, h]],
                    [[-length / 2, 0, 0], [-length / 2, depth, 0], [-length / 2, depth, h], [-length / 2, 0, h]],
                    [[length / 2, 0, 0], [length / 2, depth, 0], [length / 2, depth, h], [length / 2, 0, h]],
                ]
            ),
            "glass",
            T,
        )
        builder.add(*box((-length / 2 - 0.1, -0.2, h), (length / 2 + 0.1, depth + 0.1, h + 0.12)), "metal", T)


def container_stack(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> float:
    """One to three shipping containers stacked; returns the footprint length."""
    length = float(rng.choice([6.06, 12.19]))
    parts = [
        moved(
            box((-length / 2, -1.22, 0), (length / 2, 1.22, 2.59)),
            _at(rng.normal(0, 0.1), rng.normal(0, 0.1), 2.6 * k, rng.normal(0, 0.02)),
        )
        for k in range(int(rng.integers(1, 4)))
    ]
    builder.add(*merge(parts), "car_paint", T)
    return length


def boundary(
    builder: MeshBuilder, rng: np.random.Generator, terrain: Terrain, start: np.ndarray, end: np.ndarray, kind: str
) -> None:
    """A fence or wall on the ground from start to end (xy): 'chainlink', 'wooden', 'wall' or 'posts'
    (rural wire fence, of which a LiDAR sees the posts and a rail)."""
    direction = end - start
    length = float(np.linalg.norm(direction))
    if length < 1.0:
        return
    yaw = float(np.arctan2(direction[1], direction[0]))
    step = {"wall": 4.0, "posts": rng.uniform(3.0, 4.5)}.get(kind, rng.uniform(2.0, 3.0))
    xs = np.linspace(0, length, max(2, int(np.ceil(length / step)) + 1))
    xy = start + xs[:, None] * direction / length
    z = terrain.height(xy)
    height = {"wall": rng.uniform(1.0, 2.5), "wooden": rng.uniform(1.0, 1.9), "posts": 1.2}.get(
        kind, rng.uniform(1.5, 2.2)
    )
    if kind == "wall":
        thickness = rng.uniform(0.2, 0.35)
        parts = [
            moved(
                box(
                    (0, -thickness / 2, -0.4),
                    (xs[k + 1] - xs[k] + 0.01, thickness / 2, max(z[k], z[k + 1]) - z[k] + height),
                ),
                _at(*xy[k], z[k], yaw),
            )
            for k in range(len(xs) - 1)
        ]
        builder.add(*merge(parts), str(rng.choice(["concrete", "brick"])), None)
        return
    posts = [
        moved(box((-0.05, -0.05, -0.3), (0.05, 0.05, height + 0.05)), _at(*xy[k], z[k], yaw)) for k in range(len(xs))
    ]
    builder.add(*merge(posts), "wood" if kind in ("wooden", "posts") else "metal", None)
    bottom = 0.9 if kind == "posts" else 0.05
    panels = [
        [
            [*xy[k], z[k] + bottom],
            [*xy[k + 1], z[k + 1] + bottom],
            [*xy[k + 1], z[k + 1] + height],
            [*xy[k], z[k] + height],
        ]
        for k in range(len(xs) - 1)
    ]
    if kind == "posts":  # one visible rail
        panels = [[p[0], p[1], [*p[1][:2], p[1][2] + 0.1], [*p[0][:2], p[0][2] + 0.1]] for p in panels]
    material = {"chainlink": "fence_mesh", "wooden": "wood", "posts": "wood"}[kind]
    builder.add(*quads(panels), material, None)


def pedestrian(builder: MeshBuilder, rng: np.random.Generator, T: np.ndarray) -> None:
    """Person standing at the origin, facing +x: two legs, a torso and a head. Clothing has no material
    of its own (a new material would change the terrain's reflectance draws of every world), so it is
    plaster with a clothing-like reflectance."""
    height, width, depth = rng.uniform(1.55, 1.95), rng.uniform(0.40, 0.55), rng.uniform(0.22, 0.32)
    legs = [moved(cylinder(0.08, 0.07, 0.0, 0.47 * height, sides=6), _at(0, y, 0)) for y in (-width / 4, width / 4)]
    torso = moved(blob(rng, (depth / 2, width / 2, 0.19 * height), 0.05), _at(0, 0, 0.66 * height))
    head = moved(blob(rng, (0.1, 0.09, 0.12), 0.05), _at(0, 0, height - 0.12))
    builder.add(*merge([*legs, torso, head]), "plaster", T, rng.uniform(0.05, 0.5))
