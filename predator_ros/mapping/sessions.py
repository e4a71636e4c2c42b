"""Sessions of a multi-session map: which drive each keyframe belongs to, and where its odometry frame lies.

`LoopClosurePipeline.start_session` (after loading a saved map, or when the scan stamps restart) begins a
drive in its own odometry frame. Keyframes of different sessions share no frame until the pose graph ties
them, so the first candidates between sessions come from place recognition only; once a loop has tied the
session to the map, the radius search covers the earlier sessions' keyframes too. Pairs of two sessions
are verified prior-free (no ICP from a prior that does not exist).
"""

from __future__ import annotations

import numpy as np

from predator_ros.mapping.candidates import Candidate, CandidateSearch
from predator_ros.mapping.pose_graph import PoseGraph


class Sessions:
    def __init__(self, pose_graph: PoseGraph | None):
        self.starts = [0]  # first keyframe id of each session
        self.fresh = False  # the next keyframe is the first of a new session
        self._pose_graph = pose_graph

    def start(self, next_id: int) -> int:
        """A new session begins at keyframe `next_id`; returns its index (an empty session is just replaced)."""
        if next_id > self.starts[-1]:
            self.starts.append(next_id)
        self.fresh = True
        return len(self.starts) - 1

    def of(self, keyframe_id: int) -> int:
        return int(np.searchsorted(self.starts, keyframe_id, side="right")) - 1

    def same(self, a: int, b: int) -> bool:
        return self.of(a) == self.of(b)

    def T_map_odom(self, session: int) -> np.ndarray | None:
        """Session `session`'s odometry frame in the map frame (session 0's); None until a loop ties them."""
        if session == 0:
            return np.eye(4)
        return self._pose_graph.session_T_map_odom(session) if self._pose_graph is not None else None

    def earlier(self, count: int) -> np.ndarray:
        """Boolean mask over ids 0..count-1: keyframes of an earlier session than the current one."""
        return np.arange(count) < self.starts[-1]

    def tied(self) -> bool:
        """Whether the current session follows earlier ones and a loop has tied it to the map."""
        return len(self.starts) > 1 and self.T_map_odom(len(self.starts) - 1) is not None

    def open_elsewhere(self, candidate: Candidate, search: CandidateSearch) -> bool:
        """A candidate into an earlier session at a place the newest loops did not close: kept right after a
        loop (a place of another drive is not the place just closed)."""
        return not self.same(candidate.source_id, candidate.target_id) and not search.closed_recently(
            candidate.target_id
        )
