"""Buildings: blocks with recessed windows, doors, storefronts, balconies, parapets, roof units or
pitched roofs, optionally an L-shaped wing. Detail is sized for a 0.3 m voxel: recesses are
0.15-0.4 m deep, balconies stick out 1-1.5 m, so facades are not flat planes to a descriptor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from predator_ros.data.synthetic.mesh import MeshBuilder, box, gable_roof, merge, moved, pose, quads


@dataclass
class FacadeStyle:
    """Window pattern shared by the facades of one building, so it looks designed, not noise."""

    pitch: float
    window_width: float
    window_height: float
    sill: float
    recess: float
    storefront: bool
    balcony_probability: float
    wall_material: str
    wall_reflectance: float
    glass_reflectance: float

    @classmethod
    def draw(
        cls,
        rng: np.random.Generator,
        builder: MeshBuilder,
        floor_height: float,
        storefront: bool,
        balcony_probability: float,
    ) -> FacadeStyle:
        pitch = rng.uniform(2.4, 4.2)
        wall = str(rng.choice(["plaster", "brick", "concrete"], p=[0.5, 0.3, 0.2]))
        return cls(
            pitch,
            pitch * rng.uniform(0.35, 0.7),
            min(floor_height - 1.1, rng.uniform(1.2, 1.9)),
            rng.uniform(0.7, 1.0),
            rng.uniform(0.15, 0.4),
            storefront,
            balcony_probability,
            wall,
            builder.instance_reflectance(wall),
            builder.instance_reflectance("glass"),
        )


def _window_quads(xa: float, xb: float, za: float, zb: float, depth: float) -> tuple[np.ndarray, np.ndarray]:
    """Four reveal quads of a recess (wall) and its back pane (glass); the facade plane is y = 0."""
    reveals = np.array(
        [
            [[xa, 0, za], [xa, depth, za], [xa, depth, zb], [xa, 0, zb]],
            [[xb, 0, za], [xb, depth, za], [xb, depth, zb], [xb, 0, zb]],
            [[xa, 0, za], [xb, 0, za], [xb, depth, za], [xa, depth, za]],
            [[xa, 0, zb], [xb, 0, zb], [xb, depth, zb], [xa, depth, zb]],
        ]
    )
    pane = np.array([[[xa, depth, za], [xb, depth, za], [xb, depth, zb], [xa, depth, zb]]])
    return reveals, pane


def facade(
    builder: MeshBuilder,
    rng: np.random.Generator,
    T_world_wall: np.ndarray,
    width: float,
    z0: float,
    floors: int,
    floor_height: float,
    style: FacadeStyle,
    windows: bool,
    door: bool,
) -> None:
    """Wall in the plane y = 0 from x = 0 to width, outward normal -y, windows recessed towards +y."""
    top = floors * floor_height
    columns = int((width - 0.8) // style.pitch) if windows else 0
    margin = (width - columns * style.pitch) / 2
    wall, glass, extras = [], [], []
    balcony = rng.random(columns) < style.balcony_probability  # balconies stack up a column
    balcony_depth = rng.uniform(1.0, 1.5)
    z_cursor = z0
    for floor in range(floors):
        base = floor * floor_height
        shop = floor == 0 and style.storefront
        ww = style.pitch * 0.85 if shop else style.window_width
        za = base + (0.4 if shop else style.sill)
        zb = base + (floor_height - 0.6 if shop else style.sill + style.window_height)
        if columns == 0:
            continue
        door_column = int(rng.integers(columns)) if floor == 0 and door and not shop else -1
        xs = margin + np.arange(columns) * style.pitch + (style.pitch - ww) / 2
        # The band below the windows, split around a door that reaches down to the floor.
        cuts = [0.0] + ([xs[door_column], xs[door_column] + ww] if door_column >= 0 else []) + [width]
        for xa, xb in zip(cuts[0::2], cuts[1::2]):
            wall.append([[xa, 0, z_cursor], [xb, 0, z_cursor], [xb, 0, za], [xa, 0, za]])
        x_cursor = 0.0
        for k, xa in enumerate(xs):
            xb = xa + ww
            bottom = base if k == door_column else za
            if k == door_column:
                wall.append([[xa, 0, z_cursor], [xb, 0, z_cursor], [xb, 0, base], [xa, 0, base]])
            wall.append([[x_cursor, 0, za], [xa, 0, za], [xa, 0, zb], [x_cursor, 0, zb]])
            reveals, pane = _window_quads(xa, xb, bottom, zb, style.recess)
            wall.extend(reveals)
            glass.extend(pane)
            if floor > 0 and balcony[k]:
                extras.append(box((xa - 0.3, -balcony_depth, base - 0.15), (xb + 0.3, 0, base)))
                extras.append(box((xa - 0.3, -balcony_depth, base), (xb + 0.3, -balcony_depth + 0.05, base + 1.0)))
            x_cursor = xb
        wall.append([[x_cursor, 0, za], [width, 0, za], [width, 0, zb], [x_cursor, 0, zb]])
        z_cursor = zb
    wall.append([[0, 0, z_cursor], [width, 0, z_cursor], [width, 0, top], [0, 0, top]])
    builder.add(*quads(wall), style.wall_material, T_world_wall, style.wall_reflectance)
    if glass:
        builder.add(*quads(glass), "glass", T_world_wall, style.glass_reflectance)
    if extras:
        builder.add(*merge(extras), "concrete", T_world_wall)


def block(
    builder: MeshBuilder,
    rng: np.random.Generator,
    T_world_local: np.ndarray,
    rect,
    floors: int,
    floor_height: float,
    style: FacadeStyle,
    gable: bool,
    windows: bool,
) -> None:
    """A box building over rect (x0, x1, y0, y1) of the local frame, walls from 1 m below ground."""
    x0, x1, y0, y1 = rect
    z0, top = -1.0, floors * floor_height
    # Four walls, each in its own frame: origin at a corner, x along the wall, -y outward.
    corners = [
        (x0, y0, 0.0, x1 - x0),
        (x1, y0, np.pi / 2, y1 - y0),
        (x1, y1, np.pi, x1 - x0),
        (x0, y1, -np.pi / 2, y1 - y0),
    ]
    for side, (cx, cy, yaw, width) in enumerate(corners):
        T_wall = T_world_local @ pose(cx, cy, 0.0, yaw)
        facade(
            builder,
            rng,
            T_wall,
            width,
            z0,
            floors,
            floor_height,
            style,
            windows and (side % 2 == 0 or rng.random() < 0.6),
            door=side == 0,
        )
    centre = pose((x0 + x1) / 2, (y0 + y1) / 2, 0.0)
    length, depth = x1 - x0, y1 - y0
    if gable:
        along_x = length >= depth
        roof = gable_roof(
            max(length, depth) + 0.6, min(length, depth) + 0.6, min(length, depth) * rng.uniform(0.25, 0.45), top
        )
        spin = pose(0, 0, 0, 0.0 if along_x else np.pi / 2)
        builder.add(*moved(roof, centre @ spin), "roof", T_world_local)
        return
    parts = [box((x0, y0, top - 0.05), (x1, y1, top))]
    if rng.random() < 0.6:  # parapet
        h, t = rng.uniform(0.4, 1.1), 0.25
        parts += [
            box((x0, y0, top), (x1, y0 + t, top + h)),
            box((x0, y1 - t, top), (x1, y1, top + h)),
            box((x0, y0, top), (x0 + t, y1, top + h)),
            box((x1 - t, y0, top), (x1, y1, top + h)),
        ]
    for _ in range(int(rng.integers(0, 4)) if min(length, depth) >= 6 else 0):  # roof units, stair houses
        sx, sy, sz = (
            rng.uniform(1.0, min(4.0, length / 3)),
            rng.uniform(1.0, min(4.0, depth / 3)),
            rng.uniform(0.8, 3.0),
        )
        cx, cy = rng.uniform(x0 + sx, x1 - sx), rng.uniform(y0 + sy, y1 - sy)
        parts.append(box((cx - sx / 2, cy - sy / 2, top), (cx + sx / 2, cy + sy / 2, top + sz)))
    builder.add(*merge(parts), "roof", T_world_local)


def building(
    builder: MeshBuilder,
    rng: np.random.Generator,
    T_world_local: np.ndarray,
    length: float,
    depth: float,
    floors: int,
    gable: bool,
    storefront: bool,
    balcony_probability: float,
    windows: bool,
) -> None:
    """Building filling [-l/2, l/2] x [-d/2, d/2] with its front at y = -d/2; sometimes an L-shaped
    rear wing, sometimes a set-back top storey (city) so outlines vary."""
    floor_height = rng.uniform(2.8, 3.6)
    style = FacadeStyle.draw(rng, builder, floor_height, storefront, balcony_probability)
    hl, hd = length / 2, depth / 2
    main_depth = depth if depth < 12 or rng.random() < 0.5 else depth * rng.uniform(0.55, 0.8)
    block(builder, rng, T_world_local, (-hl, hl, -hd, -hd + main_depth), floors, floor_height, style, gable, windows)
    if main_depth < depth:
        wing = length * rng.uniform(0.3, 0.6)
        x0 = -hl if rng.random() < 0.5 else hl - wing
        block(
            builder,
            rng,
            T_world_local,
            (x0, x0 + wing, -hd + main_depth - 0.5, hd),
            max(1, floors - int(rng.integers(0, 3))),
            floor_height,
            style,
            gable,
            windows,
        )
    elif not gable and floors >= 4 and rng.random() < 0.3:
        inset = rng.uniform(1.5, 3.0)
        T_top = T_world_local @ pose(0, 0, floors * floor_height)
        block(
            builder,
            rng,
            T_top,
            (-hl + inset, hl - inset, -hd + inset, hd - inset),
            1,
            floor_height,
            style,
            False,
            windows,
        )
