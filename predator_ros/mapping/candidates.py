"""Loop candidates: earlier keyframes near a new one, excluding the recent past.

A candidate must lie within `search_radius` of the query (in the best pose estimate available,
i.e. loop-corrected when a pose graph runs), be at least `min_travel` metres back along the path
AND `min_time_gap` seconds older (a robot standing still or driving fast each defeats one of the
two alone), and still hold its cloud. Of those, `max_candidates` are kept: first the closest
keyframe of each earlier pass through the place (a run of consecutive keyframe ids), nearest pass
first, then the next closest overall. Without that, a crossing driven twice before hands all its
slots to the pass that happens to be closest, and the other revisit is never verified. After an
accepted loop, the keyframes before the next `min_interval` search nothing: a revisit adds a loop every
`min_interval` keyframes, spread along it, and the verifier one pass at a time. (The loop's own keyframe still
verifies its candidates to other passes, SAME_PLACE_IDS or more ids from the place it closed.)

`gather` is the pipeline's candidate step: the radius search, then the keyframes that look alike (place
recognition), wherever drift or a load put them, and across sessions (sessions.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.mapping.config import LoopConfig

# One source's candidates into one pass are its closest keyframe there and that keyframe's neighbours: target ids
# closer than this to an accepted loop's target aim at the place that loop closed (whatever loop.min_interval is).
SAME_PLACE_IDS = 5


class Candidate(NamedTuple):
    source_id: int  # the new keyframe
    target_id: int  # the earlier keyframe it may close a loop with
    distance: float  # between their estimated positions (m); nan for external requests
    external: bool = False  # requested from outside (service): skips the search, not the checks
    init_T_target_source: np.ndarray | None = None  # caller's prior, else the pipeline predicts one
    origin: str = "radius"  # which source proposed it: "radius" or "place_recognition" (no position prior)


def far_back(query_id: int, stamps: np.ndarray, travelled: np.ndarray, config: LoopConfig) -> np.ndarray:
    """Boolean mask over ids 0..query_id-1: at least `min_travel` back along the path AND `min_time_gap` older."""
    return (travelled[query_id] - travelled[:query_id] >= config.min_travel) & (
        stamps[query_id] - stamps[:query_id] >= config.min_time_gap
    )


def merge(radius: list[Candidate], retrieved: list[Candidate]) -> list[Candidate]:
    """Radius candidates, then the retrieved ones aiming at another keyframe (each pair is verified once)."""
    targets = {c.target_id for c in radius}
    return radius + [c for c in retrieved if c.target_id not in targets]


def gather(
    query_id: int,
    place,
    positions: np.ndarray,
    keyframes,
    search: CandidateSearch,
    places,
    sessions,
    config: LoopConfig,
    suppressed: bool,
) -> list[Candidate]:
    """Candidates of the new keyframe `query_id` (its place recognition handle `place`): radius search in the
    best `positions` (N, 3), then retrieval by `places` (a PlaceRecognition, or None). `keyframes`: the
    KeyframeBuffer; `sessions`: the pipeline's Sessions. When `suppressed` (just after a loop), only the
    candidates into an earlier session at a place the loop did not close are kept."""
    earlier_session = sessions.earlier(query_id + 1)
    tied = sessions.tied()
    stamps, travelled, has_cloud = keyframes.stamps, keyframes.travelled, keyframes.has_cloud()
    # Once a loop tied this session to the map, positions are comparable: earlier sessions' keyframes nearby are
    # candidates too (far back in travel and time by construction).
    radius_targets = has_cloud if tied else has_cloud & ~earlier_session
    candidates = search.find(query_id, positions, stamps, travelled, radius_targets, earlier_session if tied else None)
    if places is not None:
        allowed = (far_back(query_id, stamps, travelled, config) | earlier_session[:query_id]) & has_cloud[:query_id]
        candidates = merge(candidates, places.find(query_id, place, allowed, positions, config))
    if suppressed:
        candidates = [c for c in candidates if sessions.open_elsewhere(c, search)]
    return candidates


class CandidateSearch:
    """Radius search over keyframe positions with a k-d tree over a prefix plus a brute-force tail.

    Positions only grow at the end (new keyframes), so the tree is rebuilt only once the unindexed
    tail exceeds a quarter of the tree, or when positions change (after a pose-graph optimisation):
    queries stay O(log N) amortised for thousands of keyframes.
    """

    def __init__(self, config: LoopConfig):
        self.config = config
        self._tree: cKDTree | None = None
        self._indexed = 0  # keyframes 0.._indexed-1 are in the tree
        self._loop_source: int | None = None  # source keyframe of the newest accepted loops
        self._loop_targets: list[int] = []  # their target keyframes

    def positions_changed(self, first_id: int = 0) -> None:
        """The positions of keyframes `first_id` on have moved: the tree is rebuilt if it holds any of them."""
        if first_id < self._indexed:
            self._tree, self._indexed = None, 0

    def loop_accepted(self, source_id: int, target_id: int) -> None:
        """Remember an accepted loop: it suppresses the searches right after it (see `suppressed`)."""
        if self._loop_source is None or source_id > self._loop_source:
            self._loop_source, self._loop_targets = source_id, [target_id]
        elif source_id == self._loop_source:
            self._loop_targets.append(target_id)

    def closed_recently(self, target_id: int) -> bool:
        """Whether `target_id` lies within SAME_PLACE_IDS of a target of the newest accepted loops."""
        return any(abs(target_id - target) < SAME_PLACE_IDS for target in self._loop_targets)

    def suppressed(self, query_id: int, target_id: int | None = None) -> bool:
        """Whether keyframe `query_id` (searching, or its candidate to `target_id`) comes too soon after
        the newest accepted loops. Other candidates of those loops' own source keyframe are dropped only
        when they aim at a place already closed (a target id within SAME_PLACE_IDS): one to another
        earlier pass ties a different part of the trajectory. The next `min_interval` - 1 keyframes search
        nothing: along a revisit, a loop every `min_interval` keyframes."""
        if self._loop_source is None:
            return False
        if query_id == self._loop_source and target_id is not None:
            return self.closed_recently(target_id)
        return query_id - self._loop_source < self.config.min_interval

    def find(
        self,
        query_id: int,
        positions: np.ndarray,
        stamps: np.ndarray,
        travelled: np.ndarray,
        verifiable: np.ndarray,
        far_back_anyway: np.ndarray | None = None,
    ) -> list[Candidate]:
        """Candidates for keyframe `query_id` among ids 0..query_id-1: closest of each pass, then closest.

        positions (N, 3), stamps (N,), travelled (N,) and verifiable (N,) bool are indexed by keyframe id;
        `far_back_anyway` (N,) bool marks keyframes exempt from the travel and time gap (another session's).
        """
        c = self.config
        radii = self.radii(query_id, travelled)
        ids = self._within_radius(positions[:query_id], positions[query_id], float(radii.max(initial=0.0)))
        old_enough = far_back(query_id, stamps, travelled, c)
        if far_back_anyway is not None:
            old_enough |= far_back_anyway[:query_id]
        ids = ids[old_enough[ids] & (np.linalg.norm(positions[ids] - positions[query_id], axis=1) <= radii[ids])]
        passes = np.cumsum(np.r_[0, np.diff(ids) > 1])  # a gap in the ids ends a pass through the place
        ids, passes = ids[verifiable[ids]], passes[verifiable[ids]]
        distances = np.linalg.norm(positions[ids] - positions[query_id], axis=1)
        order = np.argsort(distances, kind="stable")
        closest_of_pass = np.zeros(len(order), dtype=bool)
        closest_of_pass[np.unique(passes[order], return_index=True)[1]] = True
        chosen = np.r_[order[closest_of_pass], order[~closest_of_pass]][: c.max_candidates]
        return [Candidate(query_id, int(ids[i]), float(distances[i])) for i in chosen]

    def radii(self, query_id: int, travelled: np.ndarray) -> np.ndarray:
        """Search radius towards each earlier keyframe: `search_radius` plus the drift odometry may have
        gathered on the path between the two since the newest accepted loop re-anchored the estimate
        (`search_radius_growth` per metre), at most `max_search_radius`."""
        c = self.config
        since_loop = travelled[query_id] - (
            travelled[self._loop_source]
            if self._loop_source is not None and self._loop_source < query_id
            else travelled[0]
        )
        unanchored = np.minimum(travelled[query_id] - travelled[:query_id], since_loop)
        return np.minimum(
            c.search_radius + c.search_radius_growth * unanchored, max(c.max_search_radius, c.search_radius)
        )

    def _within_radius(self, positions: np.ndarray, query: np.ndarray, radius: float) -> np.ndarray:
        count = len(positions)
        if self._indexed > count:  # fewer keyframes than indexed: positions were replaced
            self.positions_changed()
        if count - self._indexed > max(64, self._indexed // 4):
            self._tree, self._indexed = cKDTree(positions), count
        in_tree = np.asarray(
            self._tree.query_ball_point(query, radius) if self._tree is not None else [], dtype=np.int64
        )
        tail = positions[self._indexed :]
        in_tail = self._indexed + np.flatnonzero(np.linalg.norm(tail - query, axis=1) <= radius)
        return np.sort(np.concatenate([in_tree, in_tail]))
