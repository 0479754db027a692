"""Splitting a native kernel's work over planes and running the pieces in threads (the kernels release the GIL)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

__all__ = ["plane_ranges", "run_jobs"]


def plane_ranges(num_planes: int, workers: int) -> list[tuple[int, int]]:
    """``num_planes`` split into at most ``workers`` contiguous ranges of near-equal size."""
    workers = max(1, min(workers, num_planes))
    bounds = [round(i * num_planes / workers) for i in range(workers + 1)]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def run_jobs(kernel: Callable[..., object], jobs: Sequence[tuple], workers: int) -> None:
    """``kernel(*job)`` for every job: in this thread for one job, else in up to ``workers`` threads; the first
    error is raised."""
    if len(jobs) == 1:
        kernel(*jobs[0])
        return
    with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), workers))) as pool:
        for done in [pool.submit(kernel, *job) for job in jobs]:
            done.result()
