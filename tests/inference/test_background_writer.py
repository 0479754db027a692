"""BackgroundWriter: one job at a time in order, errors come back to the caller, a failed caller still waits."""

from __future__ import annotations

import threading
import time

import pytest

from ramvsnet.inference.background_writer import BackgroundWriter


def test_jobs_run_in_order_one_at_a_time_off_the_callers_thread() -> None:
    events: list[tuple[str, int]] = []
    threads: set[int] = set()

    def job(i: int):
        def run() -> None:
            events.append(("start", i))
            threads.add(threading.get_ident())
            time.sleep(0.02)
            events.append(("end", i))
        return run

    with BackgroundWriter() as writer:
        for i in range(4):
            writer.submit(job(i))
            assert sum(1 for kind, _ in events if kind == "start") - sum(1 for kind, _ in events if kind == "end") <= 1
    assert events == [(kind, i) for i in range(4) for kind in ("start", "end")]
    assert threads and threading.get_ident() not in threads
    assert writer.write_s >= 4 * 0.02 and 0 <= writer.wait_s <= writer.write_s + 0.1


def test_a_jobs_error_comes_back_from_the_next_submit_or_from_close() -> None:
    def fail() -> None:
        raise OSError("disk full")

    writer = BackgroundWriter()
    writer.submit(fail)
    with pytest.raises(OSError, match="disk full"):
        writer.submit(lambda: None)
    writer.close()

    with pytest.raises(OSError, match="disk full"):
        with BackgroundWriter() as last:
            last.submit(fail)


def test_a_failing_caller_waits_for_the_job_in_flight_and_keeps_its_own_error() -> None:
    done = threading.Event()

    def slow() -> None:
        time.sleep(0.1)
        done.set()

    def slow_and_failing() -> None:
        slow()
        raise OSError("the job's error")

    for job in (slow, slow_and_failing):
        done.clear()
        with pytest.raises(KeyError, match="the caller's error"):
            with BackgroundWriter() as writer:
                writer.submit(job)
                raise KeyError("the caller's error")
        assert done.is_set()  # the with block ended only after the job: its files were complete before clean-up


def test_the_writer_thread_exists_before_the_first_job() -> None:
    """The thread starts in the constructor, so no submit has to start it (a signal during that start would leave
    a thread the shutdown does not wait for)."""
    before = {t.ident for t in threading.enumerate()}
    writer = BackgroundWriter()
    started = [t for t in threading.enumerate() if t.ident not in before]
    assert [t.name.startswith("ramvsnet-writer") for t in started] == [True]
    ran_in = []
    writer.submit(lambda: ran_in.append(threading.get_ident()))
    writer.close()
    assert ran_in == [started[0].ident]
