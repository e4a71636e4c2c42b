"""The parallel tasks of a batch that need the verifier: encode a keyframe, verify a cross-bag pair.

Each worker process builds the verification (loads the PREDATOR weights) once and keeps it: Ray
reuses its worker processes, so later tasks in the same process start at once.
"""

from __future__ import annotations

import dataclasses
import time
from functools import lru_cache

import numpy as np

from predator_ros.batch.settings import BatchSettings
from predator_ros.evaluation import LoopRecord
from predator_ros.geometry.transforms import invert
from predator_ros.mapping import Candidate, Keyframe
from predator_ros.mapping.acceptance import verify_and_decide
from predator_ros.mapping.events import loop_event


@lru_cache(maxsize=2)
def verification(method: str, weights: str | None, device: str):
    from predator_ros.mapping.verifiers import build_verification

    return build_verification(method, weights, device)


def for_settings(settings: BatchSettings):
    return verification(settings.method, settings.weights, settings.device)


def encode(keyframe: Keyframe, settings: BatchSettings):
    """(the keyframe's encoding, seconds): what LoopClosurePipeline caches on a keyframe (None: no encoder)."""
    started = time.perf_counter()
    encoder = for_settings(settings).encoder
    return (None if encoder is None else encoder(keyframe)), time.perf_counter() - started


def verify(
    candidate: Candidate, source: Keyframe, target: Keyframe, source_encoding, target_encoding, settings: BatchSettings
) -> tuple[LoopRecord, float]:
    """(record, seconds) of one cross-bag pair, judged as the pipeline judges a place-recognition candidate:
    the global estimate only (no odometry links two bags, so no from-prior hypothesis), the same acceptance.

    The record's ids are keyframe ids within their own bags; T_predicted is the two odometry poses read as
    if the bags shared a frame, which they do not: it only fills the reported deviation."""
    started = time.perf_counter()
    source = dataclasses.replace(source, encoding=source_encoding)
    target = dataclasses.replace(target, encoding=target_encoding)
    T_predicted = invert(target.T_odom_base) @ source.T_odom_base
    config = settings.config
    result, decision = verify_and_decide(
        for_settings(settings).verifier, source, target, T_predicted, T_predicted, np.inf, config.acceptance
    )
    event = loop_event(candidate, source, target, result, decision, config.keyframe.voxel_size, np.eye(4))
    return LoopRecord.from_event(event, settings.method), time.perf_counter() - started
