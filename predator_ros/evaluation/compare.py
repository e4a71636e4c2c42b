"""Verify every candidate pair of a run with other methods too, under the same acceptance logic.

The replay's pipeline verifies candidates with its own method; wrapping its verifier with
`Comparison.wrap` also registers each pair with every comparison method, from the same initial
guess, and judges the result with `decide` against the same odometry prediction (the pipeline's
`odometry_between`) and path length.
Comparison results never reach the pose graph: the candidate stream (which the primary method's
loops shape through loop.min_interval and the corrected search positions) is the same for all.
Each method brings its own AcceptanceConfig, so checks a method cannot pass can be switched off
for it (ICP and GICP report no RANSAC inliers; predator_ros.mapping.verifiers.mapping_config_for).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from predator_ros.evaluation.records import LoopRecord
from predator_ros.mapping import Candidate, Keyframe, LoopDecision, Verifier, decide
from predator_ros.mapping.config import AcceptanceConfig
from predator_ros.mapping.events import loop_event

# register(source points, target points, init_T_target_source) -> RegistrationResult
Register = Callable[[np.ndarray, np.ndarray, np.ndarray], object]


@dataclass
class ComparedMethod:
    name: str
    register: Register
    acceptance: AcceptanceConfig
    records: list[LoopRecord] = field(default_factory=list)


class Comparison:
    def __init__(self, methods: list[ComparedMethod], voxel_size: float):
        self.methods = methods
        self.voxel_size = voxel_size
        # (source id, target id) -> T_target_source predicted by odometry: the pipeline's odometry_between, set
        # once the pipeline exists (it needs the wrapped verifier first), so all methods face one prediction.
        self.odometry_between: Callable[[int, int], np.ndarray] | None = None

    def wrap(self, verifier: Verifier) -> Verifier:
        """`verifier` that also verifies each pair with every comparison method (before it, so a
        failing primary verification still leaves the comparison complete)."""

        def verify(source: Keyframe, target: Keyframe, init_T_target_source: np.ndarray):
            for method in self.methods:
                method.records.append(self._verify(method, source, target, init_T_target_source))
            return verifier(source, target, init_T_target_source)

        return verify

    def _verify(
        self, method: ComparedMethod, source: Keyframe, target: Keyframe, init_T_target_source: np.ndarray
    ) -> LoopRecord:
        T_odometry = self.odometry_between(source.id, target.id)
        path_length = abs(source.travelled - target.travelled)
        start = time.perf_counter()
        try:
            result = method.register(source.points, target.points, init_T_target_source)
            decision = decide(result, T_odometry, path_length, method.acceptance)
        except Exception as error:  # one failing pair must not stop the comparison (as in the pipeline)
            result, decision = (
                None,
                LoopDecision(False, f"rejected: verification failed: {error!r}", {}, ("verification_error",)),
            )
        elapsed = time.perf_counter() - start
        event = loop_event(
            Candidate(source.id, target.id, float("nan")), source, target, result, decision, self.voxel_size, np.eye(4)
        )
        record = LoopRecord.from_event(event, method.name)
        record.time_s = elapsed
        return record
