"""bench.run: keys that could not be measured are absent, never zero or stale."""

from __future__ import annotations

import json
import sys
import types

import pytest

from bench import run as bench_run


@pytest.fixture
def results_files(tmp_path, monkeypatch):
    monkeypatch.setattr(bench_run, "RESULTS", tmp_path / "results.json")
    monkeypatch.setattr(bench_run, "SOURCES", tmp_path / "results_sources.json")
    return tmp_path


def _fake(monkeypatch, name: str, run) -> None:
    module = types.ModuleType(f"bench.{name}")
    module.run = run
    monkeypatch.setitem(sys.modules, f"bench.{name}", module)


def test_unmeasured_keys_are_left_out(results_files, monkeypatch):
    _fake(monkeypatch, "fake_a", lambda: {"a_s": 1.5, "a_missing": None, "a_nan": float("nan")})
    assert bench_run.main(["fake_a"]) == 0
    results = json.loads((results_files / "results.json").read_text())
    assert results["a_s"] == 1.5 and "a_missing" not in results and "a_nan" not in results
    assert json.loads((results_files / "results_sources.json").read_text()) == {"a_s": "fake_a"}


def test_a_failing_benchmark_removes_its_stale_keys(results_files, monkeypatch):
    _fake(monkeypatch, "fake_a", lambda: {"a_s": 1.5})
    _fake(monkeypatch, "fake_b", lambda: {"b_s": 2.0})
    assert bench_run.main(["fake_a", "fake_b"]) == 0

    def broken():
        raise RuntimeError("no device")

    _fake(monkeypatch, "fake_a", broken)
    assert bench_run.main(["fake_a"]) == 1
    results = json.loads((results_files / "results.json").read_text())
    assert "a_s" not in results and results["b_s"] == 2.0
