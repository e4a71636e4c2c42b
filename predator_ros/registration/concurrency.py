"""Two encodings at once, and work that yields the CPU.

Half of PREDATOR's encoding (voxel grid, neighbour search, kernel influences) is single-threaded numpy that
releases the GIL, so two clouds encoded on two threads overlap: two os128 clouds 0.90 -> 0.69 s on 2 cores.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

First = TypeVar("First")
Second = TypeVar("Second")


def run_both(first: Callable[[], First], second: Callable[[], Second]) -> tuple[First, Second]:
    """(first(), second()), with second on a second thread meanwhile; an exception of either is raised."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        second_result = pool.submit(second)
        return first(), second_result.result()


def yield_cpu(niceness: int) -> None:
    """Lower the calling thread's priority by `niceness` (Linux nice values are per thread, and the threads it
    starts from now on, torch's and Open3D's included, inherit it); a no-op at 0 or where it is not supported."""
    if niceness <= 0 or not hasattr(os, "setpriority"):
        return
    thread = threading.get_native_id()
    os.setpriority(os.PRIO_PROCESS, thread, min(19, os.getpriority(os.PRIO_PROCESS, thread) + niceness))
