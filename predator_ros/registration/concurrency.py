"""Two encodings at once.

Half of PREDATOR's encoding (voxel grid, neighbour search, kernel influences) is single-threaded numpy that
releases the GIL, so two clouds encoded on two threads overlap: two os128 clouds 0.90 -> 0.69 s on 2 cores.
"""

from __future__ import annotations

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
