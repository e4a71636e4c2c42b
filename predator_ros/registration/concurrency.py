"""Two encodings at once, work that yields the CPU, and the CPU a process and its children used.

Half of PREDATOR's encoding (voxel grid, neighbour search, kernel influences) is single-threaded numpy that
releases the GIL, so two clouds encoded on two threads overlap: two os128 clouds 0.90 -> 0.69 s on 2 cores.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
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


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process so far (its own, not its children's; Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def child_pids(pid: int) -> list[int]:
    """The live child processes of `pid` (Linux /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):
            continue  # gone meanwhile
    return found


def process_cpu(pid: int | None = None) -> dict[str, float]:
    """CPU seconds so far of a process (default: this one) and of its live children together, e.g. the node's
    KISS-ICP and verification processes; empty where /proc is not there."""
    pid = os.getpid() if pid is None else pid
    try:
        return {"own": cpu_seconds(pid), "children": sum(cpu_seconds(child) for child in child_pids(pid))}
    except OSError:
        return {}
