"""Drives through the road network: exploration with scheduled revisits (the same street driven
again in the opposite direction, or in another lane, after a detour), lane offsets, rounded turns,
speed that drops in curves, and vehicle poses that follow the terrain.

Revisits are what loop closure is about: a scan and a much later scan near in space, seen from the
other side of the road or a few metres to the side, with partial overlap.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from predator_ros.data.synthetic.roads import RoadNetwork, polyline_frames, resample_polyline
from predator_ros.data.synthetic.terrain import Terrain
from predator_ros.geometry.transforms import from_xyz_rpy

SCAN_PERIOD = 0.1  # s, a 10 Hz spinning LiDAR
MAX_LATERAL_ACCELERATION = 2.0  # m/s^2, sets the speed in turns
U_TURN_CLEARANCE = 2.2  # m from a turning circle to the carriageway's edge: the nose of a car across the road


@dataclass(frozen=True)
class Traversal:
    road: int
    forward: bool  # from road.a to road.b
    lane: int  # 0 = rightmost lane of this direction


def _ends(network: RoadNetwork, t: Traversal) -> tuple[int, int]:
    road = network.roads[t.road]
    return (road.a, road.b) if t.forward else (road.b, road.a)


def _shortest_path(network: RoadNetwork, start: int, goal: int, banned: set[int]) -> list[tuple[int, int]] | None:
    """(road, next node) steps of the shortest drive start -> goal that avoids the banned roads."""
    best, queue, previous = {start: 0.0}, [(0.0, start)], {}
    while queue:
        cost, node = heapq.heappop(queue)
        if node == goal:
            steps = []
            while node != start:
                road, node_before = previous[node]
                steps.append((road, node))
                node = node_before
            return steps[::-1]
        if cost > best[node]:
            continue
        for road, other in network.neighbours(node):
            new = cost + network.roads[road].length
            if road not in banned and new < best.get(other, np.inf):
                best[other], previous[other] = new, (road, node)
                heapq.heappush(queue, (new, other))
    return None


def _revisit(
    network: RoadNetwork,
    target: Traversal,
    node: int,
    came_from: int,
    rng: np.random.Generator,
    u_turns: bool,
    driven: set[tuple[int, bool]],
):
    """(steps, final traversal) that drive `target`'s street again: in the opposite direction, or
    (on a multi-lane road already driven both ways) the same direction in the other lane; None if
    unreachable. Without `u_turns` the way there never turns back onto the street just driven."""
    road = network.roads[target.road]
    opposite = road.lanes < 4 or (target.road, not target.forward) not in driven
    start, end = _ends(network, target)
    banned = {target.road} if u_turns else {came_from, target.road}
    steps = _shortest_path(network, node, end if opposite else start, banned)
    if steps is None or (steps == [] and target.road == came_from and not u_turns):
        return None
    lanes = road.lanes // 2
    lane = int(rng.integers(lanes)) if opposite else (target.lane + 1) % lanes
    return steps, Traversal(target.road, target.forward != opposite, lane)


def _explore(network: RoadNetwork, node: int, came_from: int, visits: np.ndarray, rng: np.random.Generator):
    """Next steps when not revisiting: a street not driven yet if one starts here, else (mostly)
    the shortest way to the start of a random undriven street, so drives cover the network."""
    options = [(k, other) for k, other in network.neighbours(node) if k != came_from]
    fresh = [o for o in options if visits[o[0]] == 0]
    if fresh:
        return [fresh[int(rng.integers(len(fresh)))]]
    undriven = np.flatnonzero(visits == 0)
    if len(undriven) and rng.random() < 0.7:
        road = network.roads[int(undriven[rng.integers(len(undriven))])]
        steps = _shortest_path(network, node, road.a if rng.random() < 0.5 else road.b, {came_from})
        if steps:
            return steps
    return [options[int(rng.integers(len(options)))]]


def plan_route(
    rng: np.random.Generator,
    network: RoadNetwork,
    length: float,
    revisit_every: tuple[float, float] = (250.0, 600.0),
    min_detour: float = 150.0,
    compact: bool = False,
) -> list[Traversal]:
    """Road traversals covering at least `length` metres. Explores (preferring streets not yet
    driven) and every `revisit_every` metres drives a street driven at least `min_detour` metres
    earlier again: opposite direction (70 %) or same direction in another lane where there is one."""

    def lane(road):
        return int(rng.integers(network.roads[road].lanes // 2))

    road = int(rng.integers(len(network.roads)))
    route = [Traversal(road, bool(rng.random() < 0.5), lane(road))]
    driven_at = [0.0]
    total = network.roads[road].length
    next_revisit = rng.uniform(*revisit_every) * 0.5
    visits = np.zeros(len(network.roads))
    visits[road] = 1
    while total < length:
        node = _ends(network, route[-1])[1]
        came_from = route[-1].road
        old = [k for k, at in enumerate(driven_at) if total - at >= min_detour]
        driven = {(t.road, t.forward) for t in route}
        # Prefer streets not yet driven the other way: those make the hard, opposite-view loops.
        # Compact drives rather explore on than drive such a street a third time.
        unseen = [k for k in old if (route[k].road, not route[k].forward) not in driven]
        old = unseen if unseen or compact else old
        steps = None
        if total >= next_revisit and old:
            plans = []
            for k in old if compact else [old[int(rng.integers(len(old)))]]:
                plan = _revisit(network, route[k], node, came_from, rng, compact, driven)
                if plan is not None:
                    plans.append(plan)
            if plans:
                # Compact drives take the revisit with the shortest detour, others a random one.
                steps, final = min(plans, key=lambda p: sum(network.roads[k].length for k, _ in p[0]))
                next_revisit = total + rng.uniform(*revisit_every)
        if steps is None:
            steps, final = _explore(network, node, came_from, visits, rng), None
        for k, other in steps:
            route.append(Traversal(k, network.roads[k].b == other, lane(k)))
            driven_at.append(total)
            total += network.roads[k].length
            visits[k] += 1
        if final is not None:
            route.append(final)
            driven_at.append(total)
            total += network.roads[final.road].length
    return route


def _s_bend(start: np.ndarray, end: np.ndarray, heading: np.ndarray, length: float) -> np.ndarray:
    """Points (K, 2) of a cubic Bezier from `start` to `end`, leaving and arriving along the unit `heading`."""
    u = np.linspace(0, 1, max(3, int(length / 0.5)))[:, None]
    c1, c2 = start + heading * length / 3, end - heading * length / 3
    return (1 - u) ** 3 * start + 3 * u * (1 - u) ** 2 * c1 + 3 * u**2 * (1 - u) * c2 + u**3 * end


def _u_turn(p0: np.ndarray, forward: np.ndarray, p2: np.ndarray, radius: float) -> np.ndarray:
    """Points (K, 2) of a U-turn from p0 (unit heading `forward`) back to p2 (heading -forward) as a car makes one at
    the end of a cul-de-sac: an S-bend out to a turning circle of `radius` centred between the lanes, half of the
    circle, an S-bend back."""
    left = np.array([-forward[1], forward[0]])
    width = float(np.dot(p2 - p0, left))
    across = left if width >= 0 else -left  # towards the return lane
    radius = max(radius, abs(width) / 2)
    reach = 2.0 * radius  # each S-bend's length: it bends less than the circle
    centre = p0 + forward * reach + left * width / 2
    angles = np.linspace(-np.pi / 2, np.pi / 2, max(3, int(np.pi * radius / 0.5)))[:, None]
    circle = centre + radius * (np.cos(angles) * forward + np.sin(angles) * across)
    out = _s_bend(p0, circle[0], forward, reach)
    back = _s_bend(circle[-1], p2, -forward, reach)
    return np.concatenate([out[1:], circle[1:-1], back[:-1]])


def route_path(
    network: RoadNetwork, route: list[Traversal], turn: float = 9.0, turning_radius: float | None = None
) -> np.ndarray:
    """Driven centre path (P, 2): each road's lane line, joined by quadratic Bezier turns. A U-turn is a hairpin
    within the road's width (50-60 deg between two scans at speed, which no car does; every sequence made before
    `turning_radius` existed has them), or with `turning_radius` (m) a car's turn around a circle (`_u_turn`), as
    wide as the carriageway allows (where a car would turn in three moves, the sensor turns as slowly)."""
    pieces = []
    for t in route:
        road = network.roads[t.road]
        pts = road.points if t.forward else road.points[::-1]
        _, _, left = polyline_frames(pts)
        lane_line = resample_polyline(pts - road.lane_offsets()[t.lane] * left, 0.5)
        trim = int(min(turn, road.length / 3) / 0.5)
        pieces.append(lane_line[trim : len(lane_line) - trim])
    path = [pieces[0]]
    for t, prev, nxt in zip(route[:-1], pieces[:-1], pieces[1:]):
        p0, p2 = prev[-1], nxt[0]
        d0, d2 = prev[-1] - prev[-2], nxt[1] - nxt[0]
        u_turn = np.dot(d0, d2) < -0.9 * np.linalg.norm(d0) * np.linalg.norm(d2)
        if u_turn and turning_radius is not None:
            road = network.roads[t.road]
            # The circle stays on the carriageway: beyond it stand hedges, parked cars and fences.
            radius = min(turning_radius, road.lanes * road.lane_width / 2 - U_TURN_CLEARANCE)
            path += [_u_turn(p0, d0 / np.linalg.norm(d0), p2, radius), nxt]
            continue
        # Control point: where the incoming and outgoing lane lines meet; straight on: the midpoint;
        # a U-turn: ahead of the midpoint, which makes a hairpin.
        A = np.column_stack([d0, -d2])
        control = (p0 + p2) / 2
        if u_turn:
            control = control + d0 / np.linalg.norm(d0) * turn
        elif abs(np.linalg.det(A)) > 1e-6 * np.linalg.norm(d0) * np.linalg.norm(d2):
            a, _ = np.linalg.solve(A, p2 - p0)
            if 0 < a * np.linalg.norm(d0) < 3 * turn:
                control = p0 + a * d0
        u = np.linspace(0, 1, max(3, int(np.linalg.norm(p2 - p0) / 0.5)))[1:-1, None]
        path.append((1 - u) ** 2 * p0 + 2 * u * (1 - u) * control + u**2 * p2)
        path.append(nxt)
    return resample_polyline(np.concatenate(path), 0.25)


def sample_poses(
    rng: np.random.Generator,
    terrain: Terrain,
    path: np.ndarray,
    num_scans: int,
    spacing: float,
    sensor_height: float,
    strict_turns: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Sensor poses T_world_sensor (N, 4, 4) at 10 Hz along the path and their arc lengths (N,).

    Nominal speed is spacing / 0.1 s with slow random variation, capped in turns by the lateral
    acceleration, but not below 30 % of the nominal speed (a hairpin is then taken fast); with `strict_turns`
    the cap holds in every turn, down to walking pace (the tight turning circles of route_path).
    Roll and pitch follow the ground plus a little body sway."""
    s, tangent, left = polyline_frames(path)
    heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    curvature = np.abs(np.gradient(gaussian_filter1d(heading, 8), s))
    nominal = spacing / SCAN_PERIOD * np.clip(1 + gaussian_filter1d(rng.normal(0, 2.5, len(s)), 200), 0.7, 1.3)
    speed = np.minimum(nominal, np.sqrt(MAX_LATERAL_ACCELERATION / np.maximum(curvature, 1e-6)))
    limit = speed
    speed = np.maximum(gaussian_filter1d(speed, 20), 0.3 * spacing / SCAN_PERIOD)
    if strict_turns:
        speed = np.maximum(np.minimum(speed, limit), 0.5)
    scan_s = [0.0]
    while len(scan_s) < num_scans:
        scan_s.append(scan_s[-1] + np.interp(scan_s[-1], s, speed) * SCAN_PERIOD)
    scan_s = np.array(scan_s)
    if scan_s[-1] > s[-1]:
        raise ValueError(f"path of {s[-1]:.0f} m is too short for {num_scans} scans at {spacing} m spacing")
    xy = np.column_stack([np.interp(scan_s, s, path[:, d]) for d in range(2)])
    yaw = np.interp(scan_s, s, heading)
    forward = np.column_stack([np.cos(yaw), np.sin(yaw)])
    lateral = np.column_stack([-np.sin(yaw), np.cos(yaw)])
    ground = terrain.height(xy)
    slope_fwd = (terrain.height(xy + forward) - terrain.height(xy - forward)) / 2
    slope_left = (terrain.height(xy + 0.8 * lateral) - terrain.height(xy - 0.8 * lateral)) / 1.6
    sway = gaussian_filter1d(rng.normal(0, 0.01, (2, len(xy))), 5, axis=1)
    poses = np.array(
        [
            from_xyz_rpy(x, y, z + sensor_height, np.arctan(sl) + sw[0], -np.arctan(sf) + sw[1], h)
            for (x, y), z, sl, sf, h, sw in zip(xy, ground, slope_left, slope_fwd, yaw, sway.T)
        ]
    )
    return poses, scan_s


# The car's body, sampled (forward, left, up) in the sensor's frame below the sensor: a pose whose body comes within
# BODY_CLEARANCE of the world's geometry (other than the ground under it) drives through an object, which a turning
# circle wider than the road can do (the scans from inside a hedge or a parked car break LiDAR odometry).
BODY_POINTS = np.array([(x, y, 0.0) for x in (-2.0, 0.0, 2.0) for y in (-0.8, 0.0, 0.8)])
BODY_HEIGHT = 1.0  # m above the ground: clear of the road, at the height of hedges, car bodies and trunks
BODY_CLEARANCE = 0.5  # m


def collisions(scene, poses: np.ndarray, sensor_height: float) -> np.ndarray:
    """Indices of the poses T_world_sensor (N, 4, 4) whose car body (BODY_POINTS at BODY_HEIGHT) comes within
    BODY_CLEARANCE of the world mesh (an Open3D RaycastingScene); the ground under the body stays BODY_HEIGHT away."""
    import open3d as o3d

    body = BODY_POINTS + np.array([0.0, 0.0, BODY_HEIGHT - sensor_height])
    points = np.einsum("nij,kj->nki", poses[:, :3, :3], body) + poses[:, None, :3, 3]
    distance = scene.compute_distance(o3d.core.Tensor(points.reshape(-1, 3).astype(np.float32))).numpy()
    return np.flatnonzero(distance.reshape(len(poses), -1).min(axis=1) < BODY_CLEARANCE)


def find_revisits(
    positions: np.ndarray, arc_length: np.ndarray, max_distance: float = 30.0, min_separation: float = 100.0
) -> np.ndarray:
    """Pairs (i, j), i < j, of scans at most `max_distance` apart in space but driven at least
    `min_separation` metres apart along the trajectory; (M, 2) int array sorted by j."""
    tree = cKDTree(positions[:, :2])
    pairs = np.array(sorted(tree.query_pairs(max_distance)), dtype=np.int64).reshape(-1, 2)
    pairs = pairs[np.abs(arc_length[pairs[:, 1]] - arc_length[pairs[:, 0]]) >= min_separation]
    return pairs[np.argsort(pairs[:, 1], kind="stable")]


def count_revisit_events(pairs: np.ndarray, gap: int = 20) -> int:
    """Distinct revisits: runs of later scans j that find an earlier neighbour, split where j jumps."""
    if len(pairs) == 0:
        return 0
    j = np.unique(pairs[:, 1])
    return int(1 + np.count_nonzero(np.diff(j) > gap))
