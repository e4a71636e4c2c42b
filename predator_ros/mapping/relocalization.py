"""Relocalization: where in the stored map is this scan, with no prior at all?

Place recognition proposes the stored keyframes that look most alike; the pipeline's verifier
(PREDATOR, a global method) registers the scan against each, most alike first, with no prior, and
the loop acceptance judges each prior-free estimate on its geometric evidence alone. The first
accepted one gives T_map_base = T_map_keyframe @ T_keyframe_scan.
A scan of a place the map does not hold finds no accepted pair: a clear "not found". The look-alikes
are tried within `relocalization.time_budget_s`: one that would not finish in time is not started.

The relocalizer keeps its own Scan Context index of single keyframes (a query is one scan, so no
local maps), caught up with the store at each call; it shares nothing with the scan thread.

A restarted robot's odometry starts in a frame of its own. ContinuedOdometry carries it into the loaded
map's odometry frame from one relocalized scan, so new keyframes continue the saved trajectory and graph.
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import numpy as np

from predator_ros.geometry.transforms import invert
from predator_ros.geometry.voxel import voxel_downsample
from predator_ros.mapping.acceptance import verification_failed, verify_and_decide
from predator_ros.mapping.keyframes import Keyframe
from predator_ros.mapping.odometry import OdometrySource, Released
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

    def __call__(self, points: np.ndarray) -> Relocalization:
        """Find the scan `points` (N, 3, base frame) in the map."""
        started = time.perf_counter()  # the time budget counts the whole query
        pipeline = self.pipeline
        cloud = voxel_downsample(np.asarray(points, dtype=float)[:, :3], pipeline.config.keyframe.voxel_size)
        with pipeline._lock:
            self.places.catch_up(pipeline.keyframes, pipeline.keyframes.next_id)
            has_cloud, T_map_base = pipeline.keyframes.has_cloud(), pipeline.positions(full=True)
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
        pipeline = self.pipeline
        with pipeline._lock:
            lookup = pipeline.keyframes.lookup(keyframe_id)
            target = dataclasses.replace(lookup.keyframe) if lookup.ok else None
        if target is None:
            return None, lookup.reason
        try:
            pipeline._ensure_encoded(target)
        except Exception as error:
            return target, error
        return target, None


class ContinuedOdometry:
    """A new session's odometry (an OdometrySource), carried into the loaded map's odometry frame.

    The scan at `stamp` lies at `T_saved_odom_base` in the saved odometry frame (the relocalization, through
    the loaded map -> odom correction); once odometry gives that scan its pose, every pose is carried by the
    same offset T_saved_odom_odom. Scans matched before it are dropped ('before_relocalization'); when the
    relocalized scan itself was dropped (no odometry for it), `lost` is set and later ones are dropped too,
    so the caller can relocalize again.
    """

    def __init__(self, source: OdometrySource, stamp: float, T_saved_odom_base: np.ndarray):
        self.source, self.stamp, self.T_saved_odom_base = source, stamp, np.asarray(T_saved_odom_base, dtype=float)
        self.T_saved_odom_odom: np.ndarray | None = None  # fixed by the relocalized scan
        self.lost = False

    def scan(self, stamp: float, points: np.ndarray, T_odom_base: np.ndarray | None = None) -> Released:
        return self._carried(self.source.scan(stamp, points, T_odom_base))

    def odometry(self, stamp: float, T_odom_base: np.ndarray) -> Released:
        return self._carried(self.source.odometry(stamp, T_odom_base))

    def forget_odometry(self) -> Released:
        return self.source.forget_odometry()

    def close(self) -> None:
        self.source.close()

    @property
    def newest_scan(self) -> float:
        return self.source.newest_scan

    def _carried(self, released: Released) -> Released:
        matched, dropped = [], list(released.dropped)
        self.lost |= any(stamp == self.stamp for stamp, _ in released.dropped) and self.T_saved_odom_odom is None
        for scan in released.matched:
            if self.T_saved_odom_odom is None and scan.stamp == self.stamp:
                self.T_saved_odom_odom = self.T_saved_odom_base @ invert(scan.T_odom_base)
            if self.T_saved_odom_odom is None:
                self.lost |= scan.stamp > self.stamp
                dropped.append((scan.stamp, "before_relocalization"))
            else:
                matched.append(scan._replace(T_odom_base=self.T_saved_odom_odom @ scan.T_odom_base))
        return Released(matched, dropped)
