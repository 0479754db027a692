"""Thread pools for background writes whose threads all run before the first job is queued.

``ThreadPoolExecutor`` starts its threads lazily: ``submit`` queues the job, then starts a thread. A command's
SIGTERM becomes an exception in the main thread (``ramvsnet.cli``), and one raised while ``Thread.start`` waits
for the new thread leaves a thread that runs but is not yet in the pool's list, so ``shutdown(wait=True)`` does not
join it: it takes the queued job and writes into an output folder that the clean-up is removing, and a file
created after ``rmtree`` listed the folder leaves a half-removed folder behind. :func:`started_thread_pool` starts
every thread with placeholder jobs that meet at a barrier, so that no real job is queued until the pool's threads
are all running and joinable; an interrupt during that start has queued no real work.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

__all__ = ["started_thread_pool"]


def started_thread_pool(workers: int, name: str) -> ThreadPoolExecutor:
    """A ``ThreadPoolExecutor`` of ``workers`` threads (named ``name``-N), all started and idle.

    Raises:
        ValueError: ``workers`` < 1.
    """
    if workers < 1:
        raise ValueError(f"a writer pool needs at least one thread, got {workers}")
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=name)
    # each placeholder blocks its thread at the barrier, so the next submit finds no idle thread and starts one
    barrier = threading.Barrier(workers + 1)
    try:
        placeholders = [pool.submit(barrier.wait) for _ in range(workers)]
        barrier.wait()
        for placeholder in placeholders:
            placeholder.result()
    except BaseException:
        barrier.abort()  # release the threads already waiting; later arrivals return at once
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    return pool
