"""bench.mesh_command: each setting's peak memory is that of its own process, not the largest so far."""

from __future__ import annotations

import sys

import pytest

from bench.mesh_command import _timed


def test_peak_rss_is_the_commands_own() -> None:
    big = [sys.executable, "-c", "b = bytearray(300 * 2**20); b[::4096] = b'x' * len(b[::4096])"]
    small = [sys.executable, "-c", "pass"]
    _, big_rss = _timed(big)
    wall, small_rss = _timed(small)  # after the big one: RUSAGE_CHILDREN would still say 300 MiB here
    assert big_rss > 300 and small_rss < 100 and wall > 0


def test_peak_rss_is_not_the_callers() -> None:
    """A child forked from a large process starts its ru_maxrss at that process's RSS; the measuring interpreter
    keeps the caller's size out of the figure."""
    ballast = bytearray(400 * 2**20)
    ballast[::4096] = b"x" * len(ballast[::4096])
    _, rss = _timed([sys.executable, "-c", "pass"])
    assert rss < 100 and len(ballast) > 0


def test_a_failing_command_is_an_error() -> None:
    with pytest.raises(RuntimeError, match="exited with 3"):
        _timed([sys.executable, "-c", "raise SystemExit(3)"])
