"""started_thread_pool: every thread runs before the first job, and an interrupted start leaves none behind."""

from __future__ import annotations

import threading
from unittest import mock

import pytest

from ramvsnet.io.writer_threads import started_thread_pool


def _threads(name: str) -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith(name)]


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_every_thread_is_running_before_the_first_job(workers: int) -> None:
    name = f"test-started-{workers}"
    pool = started_thread_pool(workers, name)
    try:
        assert len(_threads(name)) == workers
        assert pool.submit(lambda: 7).result() == 7
        assert len(_threads(name)) == workers  # the job ran on a started thread, no new one
    finally:
        pool.shutdown(wait=True)
    assert _threads(name) == []


def test_an_interrupt_while_starting_leaves_no_thread() -> None:
    name = "test-started-interrupted"
    real_wait = threading.Barrier.wait
    calls = {"main": 0}

    def wait(self: threading.Barrier, timeout: float | None = None) -> int:
        if threading.current_thread() is threading.main_thread():
            calls["main"] += 1
            raise KeyboardInterrupt  # what a SIGTERM turned into an exception does in the main thread
        return real_wait(self, timeout)

    with mock.patch.object(threading.Barrier, "wait", wait), pytest.raises(KeyboardInterrupt):
        started_thread_pool(2, name)
    assert calls["main"] == 1
    assert _threads(name) == []


def test_a_pool_needs_a_thread() -> None:
    with pytest.raises(ValueError, match="at least one thread"):
        started_thread_pool(0, "test-none")
