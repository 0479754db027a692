"""Writing one view's outputs while the next view's forward runs.

``infer`` spends about a fifth of each view writing (depth, confidence and kept-mass PFMs, the cam, the image and,
with ``--save-volumes``, tens of MB of volumes). Those writes are numpy casts and file I/O, which release the GIL, so
they can overlap the next forward. :class:`BackgroundWriter` runs one view's writes at a time in one thread: a
submit first waits for the previous job (at most one view's arrays are held beyond the forward), and the first
error a job raised comes back from the next :meth:`~BackgroundWriter.submit` or from
:meth:`~BackgroundWriter.close`, so a failed write still stops the run before its ``run.json`` is written.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import Future
from types import TracebackType

from ramvsnet.io.writer_threads import started_thread_pool

__all__ = ["BackgroundWriter"]


class BackgroundWriter:
    """One writer thread with at most one job in flight (use as a context manager).

    Attributes:
        write_s: seconds the jobs took in the writer thread (overlapped with the caller's work).
        wait_s: seconds the caller waited for a job to finish (the part of ``write_s`` that was not overlapped).
    """

    def __init__(self) -> None:
        # the thread runs before any job is queued (see ramvsnet.io.writer_threads: a signal during a lazy start
        # would leave a thread that shutdown() does not join, writing into a run folder being removed)
        self._pool = started_thread_pool(1, "ramvsnet-writer")
        self._pending: Future[float] | None = None
        self.write_s = 0.0
        self.wait_s = 0.0

    def submit(self, job: Callable[[], None]) -> None:
        """Waits for the previous job (raising its error, if any), then starts ``job`` in the writer thread."""
        self._wait()
        self._pending = self._pool.submit(_timed, job)

    def close(self) -> None:
        """Waits for the last job and raises its error, if any; the thread is then shut down."""
        try:
            self._wait()
        finally:
            self._pool.shutdown(wait=True)

    def _wait(self) -> None:
        if self._pending is None:
            return
        pending, self._pending = self._pending, None
        tick = time.perf_counter()
        try:
            self.write_s += pending.result()
        finally:
            self.wait_s += time.perf_counter() - tick

    def __enter__(self) -> BackgroundWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        if kind is None:
            self.close()
            return
        # the caller failed: let the job in flight finish (its files are complete or under a temporary name), keep
        # the caller's error rather than the job's
        try:
            self._wait()
        except Exception:  # noqa: BLE001 - the caller's error is the one to report
            pass
        finally:
            self._pool.shutdown(wait=True)


def _timed(job: Callable[[], None]) -> float:
    tick = time.perf_counter()
    job()
    return time.perf_counter() - tick
