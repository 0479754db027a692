"""Reading many files at once: an ordered map on a few threads (file reads and image decoding release the GIL)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["read_in_threads"]

T = TypeVar("T")
R = TypeVar("R")


def read_in_threads(read: Callable[[T], R], items: Iterable[T], max_threads: int = 8) -> list[R]:
    """``[read(item) for item in items]`` on up to ``max_threads`` threads (and the CPU count): the results in the
    items' order, and the first error in that order raised, as the loop would raise it."""
    items = list(items)
    workers = max(1, min(max_threads, os.cpu_count() or 1, len(items)))
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="read") as pool:
        return list(pool.map(read, items))
