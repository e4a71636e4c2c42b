"""Road network: a jittered lattice of intersections joined by (possibly curved) roads.

Every style uses the same graph model with different block sizes, jitter, curvature and edge
dropping; the graph has no dead ends, so a vehicle can always drive on without a U-turn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

LANE_WIDTH = 3.5
PARKING_WIDTH = 2.2


@dataclass
class Road:
    a: int  # node id at points[0]
    b: int  # node id at points[-1]
    points: np.ndarray  # (K, 2) centre line from node a to node b
    lanes: int  # driving lanes, both directions together (2 or 4)
    parking: bool  # a parking lane on each side
    lane_width: float = LANE_WIDTH

    @property
    def half_width(self) -> float:
        return self.lanes * self.lane_width / 2 + (PARKING_WIDTH if self.parking else 0.0)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())

    def lane_offsets(self) -> np.ndarray:
        """Lateral offsets (m, to the right of travel) of the lane centres for one direction."""
        return (np.arange(self.lanes // 2) + 0.5) * self.lane_width


@dataclass
class RoadNetwork:
    nodes: np.ndarray  # (M, 2)
    roads: list[Road]

    def neighbours(self, node: int) -> list[tuple[int, int]]:
        """(road index, other node) for each road at a node."""
        out = []
        for k, road in enumerate(self.roads):
            if road.a == node:
                out.append((k, road.b))
            elif road.b == node:
                out.append((k, road.a))
        return out

    def dense_centre_lines(self, step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
        """Centre-line samples (P, 2) every `step` metres and the road index of each."""
        samples, index = [], []
        for k, road in enumerate(self.roads):
            pts = resample_polyline(road.points, step)
            samples.append(pts)
            index.append(np.full(len(pts), k))
        return np.concatenate(samples), np.concatenate(index)


def resample_polyline(points: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` metres of arc length along a polyline (end point included)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    targets = np.linspace(0, s[-1], max(2, int(np.ceil(s[-1] / step)) + 1))
    return np.column_stack([np.interp(targets, s, points[:, d]) for d in range(points.shape[1])])


def polyline_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length, unit tangent and left normal at each polyline point."""
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    tangent = np.gradient(points, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    return s, tangent, normal


def _curved(rng: np.random.Generator, p: np.ndarray, q: np.ndarray, curvature: float) -> np.ndarray:
    """Road between two nodes, bent sideways by up to `curvature` x its length (two harmonics)."""
    length = np.linalg.norm(q - p)
    t = np.linspace(0, 1, max(3, int(length / 2.0)))[:, None]
    normal = np.array([-(q - p)[1], (q - p)[0]]) / length
    bend = (
        curvature * length * (rng.uniform(-1, 1) * np.sin(np.pi * t) + 0.3 * rng.uniform(-1, 1) * np.sin(2 * np.pi * t))
    )
    return p + t * (q - p) + bend * normal


def _droppable(edges: list[tuple[int, int]], keep: np.ndarray, k: int, n_nodes: int) -> bool:
    """Whether edge k can go without leaving a dead end or splitting the graph."""
    trial = keep.copy()
    trial[k] = False
    kept = [e for e, flag in zip(edges, trial) if flag]
    degree = np.bincount(np.array(kept).ravel(), minlength=n_nodes)
    if degree.min() < 2:
        return False
    rows, cols = np.array(kept).T
    graph = csr_matrix((np.ones(len(kept)), (rows, cols)), shape=(n_nodes, n_nodes))
    return connected_components(graph, directed=False)[0] == 1


def make_road_network(
    rng: np.random.Generator,
    cells: tuple[int, int],
    block: tuple[float, float],
    jitter: float,
    curvature: float,
    drop_fraction: float,
    lanes: tuple[int, ...],
    lane_weights: tuple[float, ...],
    parking_probability: float,
) -> RoadNetwork:
    """Lattice of (cells+1) intersections per axis, block sizes drawn from `block`."""
    xs = np.concatenate([[0], np.cumsum(rng.uniform(*block, cells[0]))])
    ys = np.concatenate([[0], np.cumsum(rng.uniform(*block, cells[1]))])
    gx, gy = np.meshgrid(xs - xs.mean(), ys - ys.mean(), indexing="ij")
    nodes = np.column_stack([gx.ravel(), gy.ravel()])
    # No global rotation: scans live in the sensor frame, and an axis-aligned world keeps the terrain small.
    nodes += rng.uniform(-1, 1, nodes.shape) * jitter * np.mean(block)

    nx, ny = len(xs), len(ys)
    node_id = np.arange(nx * ny).reshape(nx, ny)
    edges = [(node_id[i, j], node_id[i + 1, j]) for i in range(nx - 1) for j in range(ny)]
    edges += [(node_id[i, j], node_id[i, j + 1]) for i in range(nx) for j in range(ny - 1)]
    keep = np.ones(len(edges), dtype=bool)
    for k in rng.permutation(len(edges))[: int(drop_fraction * len(edges))]:
        if _droppable(edges, keep, k, len(nodes)):
            keep[k] = False

    roads = []
    for (a, b), flag in zip(edges, keep):
        if flag:
            lanes_k = int(rng.choice(lanes, p=np.asarray(lane_weights) / np.sum(lane_weights)))
            roads.append(
                Road(
                    int(a),
                    int(b),
                    _curved(rng, nodes[a], nodes[b], curvature),
                    lanes_k,
                    bool(rng.random() < parking_probability),
                    float(rng.uniform(3.2, 3.7)),
                )
            )
    return RoadNetwork(nodes, roads)
