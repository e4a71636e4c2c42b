"""Loop-closure evaluation against ground truth: revisits, loop correctness, precision and recall.

Ground-truth revisits come from ground-truth poses and overlap alone, never from the loop
parameters being evaluated (a config that excludes every loop must not look perfect): keyframe
pairs at least REVISIT_MIN_TRAVEL metres apart along the ground-truth path, and at least
REVISIT_MIN_PATH_RATIO times their distance (the drive went away and came back: two keyframes of one
pass along a straight road, 50 m apart both ways, are not a revisit), within
REVISIT_MAX_DISTANCE of each other (only a bound on the work: farther pairs hardly overlap), with at
least MIN_REVISIT_OVERLAP of the later (source) cloud overlapping the earlier one (Eq. 1 of the paper
on the voxelised keyframe clouds, tolerance 1.5 voxels as in predator_ros.data.pairs, estimated on
at most OVERLAP_SAMPLE points of the source).

A loop is correct when its transform meets the KITTI registration criteria (RTE < 2 m, RRE < 5 deg)
against the ground-truth T_target_source. For each method, over the pairs it verified:
  precision  correct accepted loops / accepted loops
  recall     correct accepted revisits / verified revisits (the revisit pairs it was given)
and, independent of how many candidates the search produced, revisit events found: groups of
revisit pairs from one pass through a known place (both keyframes within EVENT_GAP ids of another
pair of the group), counted found when any of their pairs was accepted correctly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from predator_ros.data.pairs import default_tolerance
from predator_ros.evaluation.records import KeyframeSet, LoopRecord
from predator_ros.geometry.metrics import (
    KITTI_MAX_RRE_DEG,
    KITTI_MAX_RTE_M,
    overlap_fraction,
    relative_rotation_error_deg,
    relative_translation_error,
)
from predator_ros.geometry.transforms import invert

MIN_REVISIT_OVERLAP = 0.1
REVISIT_MIN_TRAVEL = 50.0  # m along the ground-truth path
REVISIT_MAX_DISTANCE = 50.0  # m between the keyframes
REVISIT_MIN_PATH_RATIO = 2.0  # path travelled between the keyframes / their distance
OVERLAP_SAMPLE = 3000  # source points per overlap estimate
EVENT_GAP = 10  # keyframes


@dataclass
class Revisits:
    """Ground-truth revisit pairs {(source, target): overlap} and their grouping into events."""

    overlaps: dict[tuple[int, int], float]
    events: list[list[tuple[int, int]]]

    def event_of(self, pair: tuple[int, int]) -> int | None:
        for index, event in enumerate(self.events):
            if pair in event:
                return index
        return None


def ground_truth_revisits(keyframes: KeyframeSet, T_world_base: np.ndarray) -> Revisits:
    """Revisit pairs among the keyframes, given their ground-truth poses (N, 4, 4; NaN where unknown)."""
    positions = T_world_base[:, :3, 3]
    known = np.flatnonzero(np.isfinite(positions).all(axis=1))
    steps = np.linalg.norm(np.diff(positions[known], axis=0), axis=1)
    travelled = np.full(len(positions), np.nan)
    travelled[known] = np.concatenate([[0.0], np.cumsum(steps)])
    overlaps = {}
    if len(known) >= 2:
        pairs = cKDTree(positions[known]).query_pairs(REVISIT_MAX_DISTANCE, output_type="ndarray")
        pairs = np.sort(known[pairs], axis=1)[:, ::-1]  # (later = source, earlier = target)
        tolerance, trees = default_tolerance(keyframes.voxel_size), {}
        for source, target in pairs.tolist():
            path = travelled[source] - travelled[target]
            distance = np.linalg.norm(positions[source] - positions[target])
            if (
                path < max(REVISIT_MIN_TRAVEL, REVISIT_MIN_PATH_RATIO * distance)
                or keyframes.clouds[source] is None
                or keyframes.clouds[target] is None
            ):
                continue
            if target not in trees:
                trees[target] = cKDTree(keyframes.clouds[target])
            cloud = keyframes.clouds[source]
            sample = cloud[:: max(1, len(cloud) // OVERLAP_SAMPLE)]
            T_gt = invert(T_world_base[target]) @ T_world_base[source]
            overlap = overlap_fraction(sample, keyframes.clouds[target], T_gt, tolerance, target_tree=trees[target])
            if overlap >= MIN_REVISIT_OVERLAP:
                overlaps[(source, target)] = overlap
    return Revisits(dict(sorted(overlaps.items())), group_events(list(sorted(overlaps))))


def group_events(pairs: list[tuple[int, int]], gap: int = EVENT_GAP) -> list[list[tuple[int, int]]]:
    """Connected groups of pairs, two pairs linked when both their sources and targets are within `gap`."""
    parent = list(range(len(pairs)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, (s_i, t_i) in enumerate(pairs):
        for j in range(i):
            s_j, t_j = pairs[j]
            if abs(s_i - s_j) <= gap and abs(t_i - t_j) <= gap:
                parent[root(i)] = root(j)
    groups: dict[int, list] = {}
    for i, pair in enumerate(pairs):
        groups.setdefault(root(i), []).append(pair)
    return sorted(groups.values(), key=lambda group: group[0])


@dataclass
class LoopCheck:
    """One verified pair judged against ground truth."""

    record: LoopRecord
    overlap: float  # ground-truth overlap of the source with the target; NaN when not a revisit
    revisit: bool
    rte: float
    rre_deg: float

    @property
    def correct(self) -> bool:
        return bool(self.rte < KITTI_MAX_RTE_M and self.rre_deg < KITTI_MAX_RRE_DEG)

    def as_dict(self) -> dict:
        return {
            "gt_overlap": self.overlap,
            "revisit": self.revisit,
            "rte_m": self.rte,
            "rre_deg": self.rre_deg,
            "correct": self.correct,
        }


def check_loops(records: list[LoopRecord], T_world_base: np.ndarray, revisits: Revisits) -> list[LoopCheck]:
    checks = []
    for record in records:
        T_gt = invert(T_world_base[record.target_id]) @ T_world_base[record.source_id]
        T = record.T_target_source
        finite = np.isfinite(T).all() and np.isfinite(T_gt).all()
        rte = relative_translation_error(T[:3, 3], T_gt[:3, 3]) if finite else float("nan")
        rre = relative_rotation_error_deg(T, T_gt) if finite else float("nan")
        overlap = revisits.overlaps.get(record.pair, float("nan"))
        checks.append(LoopCheck(record, overlap, record.pair in revisits.overlaps, rte, rre))
    return checks


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator else float("nan")


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def basic_metrics(records: list[LoopRecord]) -> dict:
    """What can be said of verified pairs without ground truth."""
    times = [r.time_s for r in records if np.isfinite(r.time_s)]
    return {
        "verified": len(records),
        "accepted": sum(r.accepted for r in records),
        "median_time_s": _median(times),
        "total_time_s": float(np.sum(times)) if times else 0.0,
    }


def method_metrics(checks: list[LoopCheck], revisits: Revisits) -> dict:
    """Precision, recall, revisit events found and transform errors of one method's verified pairs."""
    accepted = [c for c in checks if c.record.accepted]
    correct = [c for c in accepted if c.correct]
    verified_revisits = [c for c in checks if c.revisit]
    found = {revisits.event_of(c.record.pair) for c in correct if c.revisit}
    verified_events = {revisits.event_of(c.record.pair) for c in verified_revisits}
    found_overlaps = [c.overlap for c in correct if c.revisit]
    times = [c.record.time_s for c in checks if np.isfinite(c.record.time_s)]
    return {
        "verified": len(checks),
        "accepted": len(accepted),
        "correct": len(correct),
        "false_positives": len(accepted) - len(correct),
        "precision": _ratio(len(correct), len(accepted)),
        "verified_revisits": len(verified_revisits),
        "recall": _ratio(sum(c.correct for c in accepted if c.revisit), len(verified_revisits)),
        "revisit_pairs_found": len(found_overlaps),
        "revisit_events_found": len(found - {None}),
        "revisit_events_verified": len(verified_events - {None}),
        "revisit_events": len(revisits.events),
        "lowest_overlap_found": min(found_overlaps) if found_overlaps else float("nan"),
        "median_rte_m": _median([c.rte for c in correct]),
        "median_rre_deg": _median([c.rre_deg for c in correct]),
        "median_time_s": _median(times),
        "total_time_s": float(np.sum(times)) if times else 0.0,
    }
