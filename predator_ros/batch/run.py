"""`run_batch`: many bags processed offline at once, on Ray or (workers=1, no Ray) in this process.

Stages, each waiting for the one before (what runs in parallel is marked):
  sessions      per bag: odometry, keyframes and the bag's own loops, as `replay_bag --fast` [parallel, by bag]
  retrieval     cross-bag candidates by Scan Context, later bags querying earlier ones    [serial, ms]
  encode        PREDATOR encodings of the keyframes the candidates name                   [parallel, by keyframe]
  verify        the candidates, judged by the pipeline's acceptance                       [parallel, by pair]
  pose_graph    one pose graph over all bags, each bag a session                          [serial]
Every task is a pure function of its inputs and results are gathered in submission order, so the loops
and their order into the pose graph do not depend on the number of workers (tests/test_batch_ray.py).
"""

from __future__ import annotations

import dataclasses
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from predator_ros.batch.cluster import task_runner
from predator_ros.batch.merge import BatchLoop, merge
from predator_ros.batch.retrieval import cross_bag_candidates
from predator_ros.batch.sessions import Session, replay_session
from predator_ros.batch.settings import BatchSettings
from predator_ros.batch.verification import encode, verify
from predator_ros.evaluation import write_json

STAGES = ("sessions", "retrieval", "encode", "verify", "pose_graph")


@dataclass
class StageTiming:
    wall_s: float  # from the stage's first submission to its last result
    task_s: float = 0.0  # the tasks' own seconds added up (the stage's work, whoever did it)
    tasks: int = 0


@dataclass
class BatchResult:
    bags: list[str]
    workers: int
    ray: bool
    loops: list[BatchLoop]  # each bag's own loops (bag by bag), then the cross-bag ones (candidate order)
    trajectories: list[np.ndarray] = field(repr=False)  # per bag: T_map_base (N, 4, 4) in bag 0's frame
    T_map_odom: list[np.ndarray | None] = field(repr=False)  # per bag, None when no loop ties it to bag 0
    sessions: list[dict]  # per bag: keyframes, scans, skipped clouds, fault
    timings: dict[str, StageTiming]
    wall_s: float

    def loop_table(self) -> list[tuple[int, int, int, int, bool]]:
        """(source bag, source keyframe, target bag, target keyframe, accepted) of every loop, in order."""
        return [(*loop.key, loop.accepted) for loop in self.loops]

    def summary(self) -> dict:
        loops = [
            {
                **dataclasses.asdict(loop.record),
                "source_bag": loop.source_bag,
                "target_bag": loop.target_bag,
                "accepted_when_verified": loop.record.accepted,
                "accepted": loop.accepted,
            }
            for loop in self.loops
        ]
        return {
            "bags": self.bags,
            "workers": self.workers,
            "ray": self.ray,
            "wall_time_s": self.wall_s,
            "bags_per_hour": 3600 * len(self.bags) / self.wall_s if self.wall_s > 0 else None,
            "counts": {
                "loops": len(loops),
                "accepted": sum(loop.accepted for loop in self.loops),
                "cross_bag_accepted": sum(loop.accepted and loop.source_bag != loop.target_bag for loop in self.loops),
            },
            "sessions": [{**s, "T_map_odom": T} for s, T in zip(self.sessions, self.T_map_odom)],
            "timings": {name: dataclasses.asdict(timing) for name, timing in self.timings.items()},
            "loops": loops,
        }


def run_batch(
    bags: list[str | Path],
    out_dir: str | Path,
    workers: int = 1,
    *,
    settings: BatchSettings | None = None,
    use_ray: bool = True,
) -> BatchResult:
    """Process `bags` with `workers` CPUs; write summary.json and trajectories.npz to `out_dir`.

    use_ray=False runs every task here, one after the other: the serial run the Ray run must equal."""
    settings = settings or BatchSettings()
    started, timings = time.perf_counter(), {}

    @contextmanager
    def stage(name: str):
        timing = timings[name] = StageTiming(0.0)
        begun = time.perf_counter()
        yield timing
        timing.wall_s = time.perf_counter() - begun

    with task_runner(workers, use_ray) as tasks:
        shared = tasks.put(settings)
        with stage("sessions") as timing:
            sessions: list[Session] = tasks.get(
                [tasks.submit(replay_session, i, str(bag), shared) for i, bag in enumerate(bags)]
            )
            timing.task_s, timing.tasks = sum(s.seconds for s in sessions), len(sessions)
        with stage("retrieval") as timing:
            candidates = cross_bag_candidates(sessions, settings.config.loop, settings.query_every)
        named = sorted({key for c in candidates for key in (c.source_key, c.target_key)})
        stored = {(s.index, k.id): k for s in sessions for k in s.keyframes}
        keyframes = {key: tasks.put(stored[key]) for key in named}
        with stage("encode") as timing:
            encoded = {key: tasks.submit(encode, keyframes[key], shared, returns=2) for key in named}
            seconds = tasks.get(seconds for _, seconds in encoded.values())
            timing.task_s, timing.tasks = sum(seconds), len(seconds)
        with stage("verify") as timing:
            verified = tasks.get(
                [
                    tasks.submit(
                        verify,
                        c.candidate,
                        keyframes[c.source_key],
                        keyframes[c.target_key],
                        encoded[c.source_key][0],
                        encoded[c.target_key][0],
                        shared,
                    )
                    for c in candidates
                ]
            )
            timing.task_s, timing.tasks = sum(s for _, s in verified), len(verified)
    with stage("pose_graph"):
        merged = merge(
            sessions,
            [(c.source_bag, c.target_bag, record) for c, (record, _) in zip(candidates, verified)],
            settings.config.pose_graph,
        )
    result = BatchResult(
        [str(b) for b in bags],
        workers,
        use_ray,
        merged.loops,
        merged.trajectories,
        merged.T_map_odom,
        [
            {
                "bag": s.bag,
                "keyframes": s.keyframe_count,
                "scans": s.scans,
                "clouds_skipped": s.skipped,
                "fault": s.fault,
                "seconds": s.seconds,
            }
            for s in sessions
        ],
        timings,
        time.perf_counter() - started,
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "summary.json", result.summary())
    np.savez(out / "trajectories.npz", **{f"bag_{i}": T for i, T in enumerate(result.trajectories)})
    return result
