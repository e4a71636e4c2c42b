"""Where a batch's tasks run: in this process (the serial run: workers=1, no Ray) or on Ray.

Both offer the same three calls, so run.py has one code path whatever runs the tasks:
  put(value) -> handle          a value many tasks share (Ray: stored once in the object store)
  submit(fn, *args, returns=1)  one task (args may be handles) -> its handle, or `returns` handles for a tuple
  get(handles) -> values        in the order asked for, whatever order the tasks finished in
Ray is a local one started here (num_cpus = workers, a small object store, no dashboard) unless
RAY_ADDRESS names a running cluster, whose workers need predator_ros installed. A Ray started here is
shut down on leaving; one already running in this process (ray.init by the caller) is used as it is.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import predator_ros

OBJECT_STORE_BYTES = 256 * 2**20  # keyframe clouds and encodings of a few bags; Ray spills to disk beyond


class InProcess:
    """Every task runs at once, here, when submitted (torch on one thread meanwhile)."""

    def put(self, value):
        return value

    def submit(self, task: Callable, *args, returns: int = 1):
        return task(*args)

    def get(self, handles) -> list:
        return list(handles)


class RayTasks:
    """Every task a Ray task of one CPU (Ray then runs its threads libraries with one thread)."""

    def __init__(self, ray):
        self.ray = ray
        self._remote: dict[Callable, object] = {}

    def put(self, value):
        return self.ray.put(value)

    def submit(self, task: Callable, *args, returns: int = 1):
        if task not in self._remote:
            self._remote[task] = self.ray.remote(num_cpus=1)(task)
        return self._remote[task].options(num_returns=returns).remote(*args)

    def get(self, handles) -> list:
        return self.ray.get(list(handles))


@contextmanager
def task_runner(workers: int, use_ray: bool = True) -> Iterator[InProcess | RayTasks]:
    if not use_ray:
        import torch

        # One CPU, as a Ray task gets (Ray starts its workers with OMP_NUM_THREADS=1): the same per-task cost,
        # and no intra-op threads spinning against other processes on a busy machine.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            yield InProcess()
        finally:
            torch.set_num_threads(threads)
        return
    import ray

    started = not ray.is_initialized()
    if started and os.environ.get("RAY_ADDRESS"):
        ray.init(log_to_driver=False)  # the cluster's resources; it must have predator_ros installed
    elif started:
        # Local workers import predator_ros from where this process did (a checkout or the installed package).
        path = os.pathsep.join(
            p for p in (str(Path(predator_ros.__file__).parents[1]), os.environ.get("PYTHONPATH")) if p
        )
        ray.init(
            num_cpus=workers,
            object_store_memory=OBJECT_STORE_BYTES,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": {"PYTHONPATH": path}},
        )
    try:
        yield RayTasks(ray)
    finally:
        if started:
            ray.shutdown()
