"""Cross-bag candidates: a later bag's keyframes retrieve look-alike keyframes of the earlier bags.

No frame is shared between bags, so only appearance can propose a pair: every bag's Scan Context
descriptors go into one ScanContextIndex (the pipeline's, mapping/place_recognition.py), under global
ids (bags in order, keyframes in order), and each queried keyframe takes its top-k among the earlier
bags' keyframes. The order of the candidates is fixed by (bag, keyframe, rank), so the verification
results reach the pose graph in the same order however many workers verify them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from predator_ros.batch.sessions import Session
from predator_ros.mapping import Candidate
from predator_ros.mapping.config import LoopConfig
from predator_ros.mapping.place_recognition import ScanContextIndex


class CrossCandidate(NamedTuple):
    source_bag: int  # the later bag
    target_bag: int
    candidate: Candidate  # keyframe ids within their own bags

    @property
    def source_key(self) -> tuple[int, int]:
        return self.source_bag, self.candidate.source_id

    @property
    def target_key(self) -> tuple[int, int]:
        return self.target_bag, self.candidate.target_id


def cross_bag_candidates(sessions: list[Session], config: LoopConfig, query_every: int) -> list[CrossCandidate]:
    offsets = np.cumsum([0] + [s.keyframe_count for s in sessions])
    index = ScanContextIndex(capacity=max(int(offsets[-1]), 1))
    owner = np.repeat(np.arange(len(sessions)), [s.keyframe_count for s in sessions])  # bag of each global id
    local = np.concatenate([np.arange(s.keyframe_count) for s in sessions]).astype(int) if sessions else owner
    for session, offset in zip(sessions, offsets):
        for keyframe_id, handle in session.handles.items():
            index.add(int(offset) + keyframe_id, handle)
    verifiable = np.zeros(int(offsets[-1]), dtype=bool)
    for session, offset in zip(sessions, offsets):
        verifiable[[int(offset) + k.id for k in session.keyframes]] = True
    found = []
    for session in sessions[1:]:
        allowed = verifiable & (owner < session.index)  # the earlier bags' keyframes
        for keyframe_id in sorted(session.handles)[::query_every]:
            for match in index.query(
                session.handles[keyframe_id],
                allowed,
                config.place_recognition_top_k,
                config.place_recognition_max_distance,
            ):
                found.append(
                    CrossCandidate(
                        session.index,
                        int(owner[match.target_id]),
                        Candidate(keyframe_id, int(local[match.target_id]), float("nan"), origin="place_recognition"),
                    )
                )
    return found
