"""Reading many files at once: an ordered map on a few threads (file reads and image decoding release the GIL)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["read_in_threads", "usable_cpus"]

T = TypeVar("T")
R = TypeVar("R")


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask on Linux, e.g. under taskset or a container's cpuset),
    else the machine's count; at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def read_in_threads(read: Callable[[T], R], items: Iterable[T], max_threads: int = 8) -> list[R]:
    """``[read(item) for item in items]`` on up to ``max_threads`` threads (and :func:`usable_cpus`): the results in the
    items' order, and the first error in that order raised, as the loop would raise it."""
    items = list(items)
    workers = max(1, min(max_threads, usable_cpus(), len(items)))
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="read") as pool:
        return list(pool.map(read, items))
