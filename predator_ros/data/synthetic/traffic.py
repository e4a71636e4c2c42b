"""Moving cars and pedestrians: dynamic objects that are no part of the static world.

Each object moves at its own constant speed. Objects spread evenly over a world would rarely be seen,
so most are timed against the ego drive, near the ego car at one scan drawn per object:
- oncoming cars drive the ego route backwards, in a lane of the other direction, and meet the ego car then;
- pedestrians walk up and down the sidewalk (or shoulder) of the street the ego car is on then, beside it;
- the other cars are background traffic: a lane route of their own through the road network (planned as
  the ego drive is) from a random street, seen where it crosses or follows the drive.
An oncoming car waits at an end of the route before it starts or after it arrives. For each scan every object
is moved to its pose at the scan's time and all of them form a small ray-casting scene of their own
(`lidar.DynamicScene`), cast beside the world's. Object k draws from its own RNG stream (seed, 7, k):
the world, the drive and the other objects do not change with the count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.data.synthetic.lidar import DynamicScene
from predator_ros.data.synthetic.mesh import MeshBuilder, merge, pose
from predator_ros.data.synthetic.objects import pedestrian, vehicle
from predator_ros.data.synthetic.roads import polyline_frames, resample_polyline
from predator_ros.data.synthetic.trajectory import Traversal, plan_route, route_path
from predator_ros.geometry.transforms import invert, transform_points

KINDS = ("oncoming", "car", "pedestrian")
KIND_SHARES = (0.45, 0.15, 0.4)
CAR_SPEED = (4.0, 13.0)  # m/s
WALK_SPEED = (0.8, 1.8)  # m/s
STREET_END_MARGIN = 10.0  # metres of a street's ends that pedestrians leave out (the intersection)
# An object is left out of a scan where it would overlap the ego car: the sensor within its half length
# plus this much ahead or behind and its half width plus this much to the side.
EGO_CLEARANCE = (2.5, 1.0)


@dataclass
class MovingObject:
    kind: str  # one of KINDS
    path: np.ndarray  # (P, 2) xy the object's origin follows
    arc: np.ndarray  # (P,) arc length along the path
    heading: np.ndarray  # (P,) yaw of the path (unwrapped)
    speed: float  # m/s
    start: float  # metres along the path at time 0
    back_and_forth: bool  # to the end of the path and back again (pedestrians); cars wait at its ends
    vertices: np.ndarray  # (V, 3) mesh in the object frame (origin on the ground, facing +x)
    triangles: np.ndarray  # (T, 3)
    material: np.ndarray  # (T,) uint8
    reflectance: np.ndarray  # (T,) float32
    half_size: np.ndarray  # (2,) half length and half width of the footprint

    def pose_at(self, terrain, time: float) -> np.ndarray:
        """T_world_object at `time` (s since the first scan), on the ground."""
        travelled = self.start + self.speed * time
        length = self.arc[-1]
        backwards = False
        if self.back_and_forth:
            lap = np.mod(travelled, 2 * length)
            s, backwards = length - abs(lap - length), lap > length
        else:
            s = float(np.clip(travelled, 0.0, length))
        xy = np.array([np.interp(s, self.arc, self.path[:, d]) for d in range(2)])
        yaw = np.interp(s, self.arc, self.heading) + (np.pi if backwards else 0.0)
        return pose(xy[0], xy[1], float(terrain.height(xy)), yaw)


def _path_frames(path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, tangent, _ = polyline_frames(path)
    return s, np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))


@dataclass(frozen=True)
class EgoDrive:
    """What the objects are timed against: the ego route and where the ego car is at each scan."""

    route: list[Traversal]
    positions: np.ndarray  # (N, 2) xy of the sensor at each scan
    times: np.ndarray  # (N,) s


def _sidewalk_path(rng: np.random.Generator, world, road) -> np.ndarray:
    """A line along one side of the road, on its sidewalk (or shoulder), without the intersections."""
    _, _, left = polyline_frames(road.points)
    offset = road.half_width + world.terrain.sidewalk * rng.uniform(0.3, 0.7)
    path = resample_polyline(road.points + rng.choice([-1.0, 1.0]) * offset * left, 0.5)
    s = polyline_frames(path)[0]
    inner = (s >= STREET_END_MARGIN) & (s <= s[-1] - STREET_END_MARGIN)
    return path[inner] if inner.sum() >= 2 else path


def moving_object(rng: np.random.Generator, world, ego: EgoDrive, duration: float) -> MovingObject:
    """One object of a drawn kind (see the module docstring)."""
    network = world.network
    builder = MeshBuilder(rng)
    kind = str(rng.choice(KINDS, p=KIND_SHARES))
    speed = rng.uniform(*(WALK_SPEED if kind == "pedestrian" else CAR_SPEED))
    meet = int(rng.integers(len(ego.times)))
    where, when = ego.positions[meet], ego.times[meet]
    if kind == "oncoming":
        lanes = [int(rng.integers(network.roads[t.road].lanes // 2)) for t in ego.route]
        path = route_path(network, [Traversal(t.road, not t.forward, k) for t, k in zip(ego.route, lanes)][::-1])
    elif kind == "car":
        path = route_path(network, plan_route(rng, network, speed * duration + 100.0))
    else:
        centre_lines, road_of = network.dense_centre_lines()
        path = _sidewalk_path(rng, world, network.roads[int(road_of[cKDTree(centre_lines).query(where)[1]])])
    arc, heading = _path_frames(path)
    nearest = arc[cKDTree(path).query(where)[1]]
    if kind == "oncoming":  # beside the ego car at the meeting scan
        start = nearest - speed * when
    elif kind == "car":
        start = rng.uniform(0.0, 30.0)
    else:  # up to 20 m from the ego car at the meeting scan, walking either way
        at = np.clip(nearest + rng.uniform(-20.0, 20.0), 0.0, arc[-1])
        start = np.mod((at if rng.random() < 0.5 else 2 * arc[-1] - at) - speed * when, 2 * arc[-1])
    (pedestrian if kind == "pedestrian" else vehicle)(builder, rng, np.eye(4))
    vertices, triangles, material, reflectance = builder.build()
    half_size = np.abs(vertices[:, :2]).max(axis=0).astype(np.float64)
    return MovingObject(
        kind,
        path,
        arc,
        heading,
        speed,
        float(start),
        kind == "pedestrian",
        vertices,
        triangles,
        material,
        reflectance,
        half_size,
    )


@dataclass
class Traffic:
    terrain: object  # the world's Terrain (objects stand on it)
    objects: list[MovingObject]

    def mesh_at(self, time: float, T_world_sensor: np.ndarray):
        """World-frame vertices (V, 3) float32, triangles (T, 3) uint32, material and reflectance (T,) of the
        objects at `time`, leaving out those that would overlap the ego car at T_world_sensor; None if none is left."""
        placed = []
        for obj in self.objects:
            T = obj.pose_at(self.terrain, time)
            ego = transform_points(invert(T), T_world_sensor[None, :3, 3])[0, :2]
            if not np.all(np.abs(ego) < obj.half_size + EGO_CLEARANCE):
                placed.append((T, obj))
        if not placed:
            return None
        vertices, triangles = merge(
            [(transform_points(T, obj.vertices.astype(np.float64)), obj.triangles) for T, obj in placed]
        )
        material = np.concatenate([obj.material for _, obj in placed])
        reflectance = np.concatenate([obj.reflectance for _, obj in placed])
        return vertices.astype(np.float32), triangles.astype(np.uint32), material, reflectance

    def scene_at(self, time: float, T_world_sensor: np.ndarray) -> DynamicScene | None:
        """The objects at `time` as a ray-casting scene (see `mesh_at`); None if none is left."""
        import open3d as o3d

        mesh = self.mesh_at(time, T_world_sensor)
        if mesh is None:
            return None
        vertices, triangles, material, reflectance = mesh
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(triangles))
        return DynamicScene(scene, material, reflectance)


def make_traffic(seed: int, world, count: int, ego: EgoDrive, duration: float) -> Traffic:
    """`count` moving objects for the `duration` s of the ego drive through `world`."""
    return Traffic(
        world.terrain, [moving_object(np.random.default_rng([seed, 7, k]), world, ego, duration) for k in range(count)]
    )
