"""The serial end of a batch: one pose graph over every bag, each bag a session of its own.

Bag 0 is the map; every other bag starts a PoseGraph session (no odometry edge to the bag before it,
its frame free until a loop ties it, mapping/pose_graph.py). Then come each bag's own accepted loops,
bag by bag, and the accepted cross-bag loops in candidate order, and one GNC optimisation over all:
a loop it finds inconsistent with odometry and the other loops ends rejected, wherever it was found.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from predator_ros.batch.sessions import Session
from predator_ros.evaluation import LoopRecord
from predator_ros.mapping.config import PoseGraphConfig
from predator_ros.mapping.pose_graph import PoseGraph


@dataclass
class BatchLoop:
    """A loop of the batch: keyframe ids within their bags, accepted as the merged pose graph decided."""

    source_bag: int
    target_bag: int
    record: LoopRecord  # as verified (its own `accepted` is the verifier's and, within a bag, its graph's)
    accepted: bool  # after the merged pose graph

    @property
    def key(self) -> tuple[int, int, int, int]:
        return self.source_bag, self.record.source_id, self.target_bag, self.record.target_id


@dataclass
class MergedMap:
    loops: list[BatchLoop]  # each bag's own loops (bag by bag), then the cross-bag ones (candidate order)
    trajectories: list[np.ndarray]  # per bag: T_map_base of its keyframes (N, 4, 4), in bag 0's frame
    T_map_odom: list[np.ndarray | None]  # per bag: its odometry frame in bag 0's, None when no loop ties it


def merge(sessions: list[Session], cross: list[tuple[int, int, LoopRecord]], config: PoseGraphConfig) -> MergedMap:
    """`cross`: (source bag, target bag, record) of every verified cross-bag pair, in candidate order."""
    offsets = np.cumsum([0] + [s.keyframe_count for s in sessions])
    graph = PoseGraph(config)
    for session, offset in zip(sessions, offsets):
        if session.index:
            graph.start_session()
        for keyframe_id, (T_odom_base, edge, matched) in enumerate(zip(session.poses, session.edges, session.matched)):
            graph.add_keyframe(int(offset) + keyframe_id, T_odom_base, edge, matched)
    loops = [
        BatchLoop(s.index, s.index, record, record.accepted and record.pair in s.kept)
        for s in sessions
        for record in s.loops
    ]
    loops += [BatchLoop(source, target, record, record.accepted) for source, target, record in cross]
    edges: dict[tuple[int, int], list[BatchLoop]] = {}
    for loop in (loop for loop in loops if loop.accepted):
        ids = (
            int(offsets[loop.source_bag]) + loop.record.source_id,
            int(offsets[loop.target_bag]) + loop.record.target_id,
        )
        edges.setdefault(ids, []).append(loop)
        graph.add_loop(*ids, loop.record.T_target_source, optimize=False)
    if graph.loop_count:
        for edge in graph.optimize():
            for loop in edges[edge.source_id, edge.target_id]:
                loop.accepted = False
    poses = graph.poses()
    return MergedMap(
        loops,
        [poses[offsets[i] : offsets[i + 1]] for i in range(len(sessions))],
        [graph.session_T_map_odom(i) for i in range(len(sessions))],
    )
