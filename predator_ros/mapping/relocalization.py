"""Relocalization: where in the stored map is this scan, with no prior at all?

Place recognition proposes the stored keyframes that look most alike; the pipeline's verifier
(PREDATOR, a global method) registers the scan against each, most alike first, with no prior, and
the loop acceptance judges each prior-free estimate on its geometric evidence alone. The first
accepted one gives T_map_base = T_map_keyframe @ T_keyframe_scan.
A scan of a place the map does not hold finds no accepted pair: a clear "not found". The look-alikes
are tried within `relocalization.time_budget_s`: one that would not finish in time is not started.

The relocalizer keeps its own Scan Context index of single keyframes (a query is one scan, so no
local maps), caught up with the store at each call; it shares nothing with the scan thread.

Start-up relocalization (StartUpRelocalization; the node's load_directory and relocalization.on_start): each
new scan is looked up in the loaded map, with no prior, until one is found (or relocalization.start_attempts
are spent); only then does mapping go on, with the new odometry carried into the saved frame
(odometry.ContinuedOdometry), so the robot continues in the old map frame. Scans before are not mapped.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.acceptance import verification_failed, verify_and_decide
from predator_ros.mapping.keyframes import Keyframe
from predator_ros.mapping.place_recognition import PlaceRecognition
from predator_ros.registration.concurrency import run_both


class Relocalization(NamedTuple):
    found: bool
    reason: str  # why found or not, human-readable
    T_map_base: np.ndarray | None  # 4x4 pose of the scan in the map frame; None when not found
    keyframe_id: int | None  # the stored keyframe it was registered against
    evidence: dict  # acceptance signals and descriptor distance of the match; per candidate tried, its reason
    tried: list[tuple[int, float, str]]  # (keyframe id, descriptor distance, decision reason), in order


class Relocalizer:
    def __init__(self, pipeline, top_k: int = 5, max_distance: float = 0.5):
        """`pipeline`: a LoopClosurePipeline holding the map (e.g. loaded from a directory)."""
        self.pipeline, self.top_k, self.max_distance = pipeline, top_k, max_distance
        self.places = PlaceRecognition("scan_context", local_map=1, capacity=pipeline.config.keyframe.max_clouds)
        self._places_lock = threading.Lock()  # a service request and the start-up may query at once

    def __call__(self, points: np.ndarray) -> Relocalization:
        """Find the scan `points` (N, 3, base frame) in the map."""
        started = time.perf_counter()  # the time budget counts the whole query
        pipeline = self.pipeline
        cloud = voxel_downsample(np.asarray(points, dtype=float)[:, :3], pipeline.config.keyframe.voxel_size)
        with self._places_lock:
            has_cloud, T_map_base = pipeline.index_stored(self.places)
            matches = self.places.index.query(
                self.places.index.describe(-1, cloud), has_cloud, self.top_k, self.max_distance
            )
        if not matches:
            return Relocalization(
                False, f"not found: no stored keyframe looks alike (of {int(has_cloud.sum())})", None, None, {}, []
            )
        query = Keyframe(-1, float("nan"), np.eye(4), 0.0, cloud)
        began = time.perf_counter()

        def encode_query():
            if pipeline.encoder is not None:
                query.encoding = pipeline.encoder(query)

        # The most alike keyframe is encoded while the query is.
        _, first = run_both(encode_query, lambda: self._encoded_keyframe(matches[0].target_id))
        prepared = {matches[0].target_id: first}
        tried, slowest = [], 0.0
        budget = pipeline.config.relocalization.time_budget_s
        for match in matches:
            if tried and time.perf_counter() - started + slowest > budget:  # the next one would not finish in time
                break
            if match.target_id in prepared:  # its time counts from the prefetch, the query's encoding included
                target, problem = prepared.pop(match.target_id)
            else:
                began = time.perf_counter()
                target, problem = self._encoded_keyframe(match.target_id)
            if target is None:
                tried.append((match.target_id, match.distance, problem))
                continue
            if problem is not None:  # a failing keyframe is one candidate less
                decision = verification_failed(problem)
            else:
                _, decision = verify_and_decide(
                    pipeline.verifier,
                    query,
                    target,
                    None,
                    np.eye(4),
                    0.0,  # no prior
                    pipeline.config.acceptance,
                )
            tried.append((match.target_id, match.distance, decision.reason))
            slowest = max(slowest, time.perf_counter() - began)
            if decision.accepted:
                evidence = {**decision.signals, "descriptor_distance": match.distance}
                return Relocalization(
                    True,
                    decision.reason,
                    T_map_base[target.id] @ decision.result.T_target_source,
                    target.id,
                    evidence,
                    tried,
                )
        untried = (
            f" ({len(matches) - len(tried)} more not tried within {budget:g} s)" if len(tried) < len(matches) else ""
        )
        return Relocalization(
            False, f"not found: none of {len(tried)} look-alike keyframes verified{untried}", None, None, {}, tried
        )

    def _encoded_keyframe(self, keyframe_id: int) -> tuple[Keyframe | None, str | Exception | None]:
        """(a copy of the stored keyframe, encoded, and None), (None, why it is not stored) or (the copy, the
        encoder's error). The encoding is cached on the stored keyframe: a second query there is cheap."""
        target, reason = self.pipeline.stored_copy(keyframe_id)
        if target is None:
            return None, reason
        try:
            self.pipeline.encode_keyframe(target)
        except Exception as error:
            return target, error
        return target, None


class StartUpRelocalization:
    """The relocalizer of a node: requests (counted), and at start-up each new scan until one is found.

    `report` is what ~/stats shows: on_start ('off', 'pending', 'found', 'not_found'), the start attempts, where
    the start-up scan was found, and the requests and how many found their scan."""

    def __init__(self, pipeline, on_start: bool):
        self.pipeline, self.relocalizer = pipeline, Relocalizer(pipeline)  # indexes the map on first use
        self.pending = on_start
        self.report = {
            "on_start": "pending" if on_start else "off",
            "start_attempts": 0,
            "start_keyframe_id": None,
            "start_T_map_base": None,
            "requests": 0,
            "found": 0,
        }

    def relocalize(self, points: np.ndarray) -> Relocalization:
        """Find a scan in the map with no prior (service or start-up); counted in `report`."""
        found = self.relocalizer(points)
        self.report["requests"] += 1
        self.report["found"] += found.found
        return found

    def admit(self, stamp: float, points: np.ndarray, note: Callable[[str, str], None]) -> bool:
        """Whether mapping may go on with the scan at `stamp`: True unless the start-up has not found a scan
        yet. `note(level, message)` hears what happened: level 'info', 'warning', or 'not_relocalized' for a
        scan that is not mapped."""
        if self.pipeline.release_lost_odometry():  # the relocalized scan got no odometry
            self.pending, self.report["on_start"] = True, "pending"
            note("warning", "the relocalized scan got no odometry: relocalizing again")
        if not self.pending:
            return True
        report, attempts = self.report, self.pipeline.config.relocalization.start_attempts
        report["start_attempts"] += 1
        found = self.relocalize(points)
        if found.found:
            self.pipeline.continue_odometry(stamp, invert(self.pipeline.T_map_odom()) @ found.T_map_base)
            self.pending = False
            report.update(
                on_start="found",
                start_keyframe_id=found.keyframe_id,
                start_T_map_base=np.round(found.T_map_base, 4).tolist(),
            )
            x, y, z = found.T_map_base[:3, 3]
            note(
                "info",
                f"relocalized the scan at {stamp:.3f} s in the loaded map at ({x:.2f}, {y:.2f}, {z:.2f}) m, "
                f"at keyframe {found.keyframe_id} (attempt {report['start_attempts']}): {found.reason}; "
                "mapping continues in the saved map frame",
            )
            return True
        if report["start_attempts"] >= attempts:
            self.pending = False
            report["on_start"] = "not_found"
            note(
                "warning",
                f"start-up relocalization gave up after {attempts} scans ({found.reason}); mapping goes "
                "on unrelocalized, in the saved odometry frame",
            )
            return True
        note(
            "not_relocalized",
            f"the scan at {stamp:.3f} s is not mapped: {found.reason} "
            f"(start-up relocalization, attempt {report['start_attempts']} of {attempts})",
        )
        return False
