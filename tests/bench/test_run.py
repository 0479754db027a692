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


def test_gpu_bench_measures_nothing_without_cuda(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without CUDA the GPU benchmark returns no keys and makes no CUDA call but the availability check."""
    import torch

    from bench import gpu

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("a CUDA call on a machine without CUDA")

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for name in ("synchronize", "get_device_name", "max_memory_allocated", "reset_peak_memory_stats", "empty_cache"):
        monkeypatch.setattr(torch.cuda, name, forbidden)
    assert gpu.run() == {}


def test_gpu_bench_steps_run_on_the_cpu_at_a_tiny_size() -> None:
    """The forward and AMP training code of ``bench.gpu`` runs (on the CPU here; peak memory is then absent)."""
    import torch

    from bench import gpu

    forward = gpu._forward("casmvsnet", 64, 96, 2, torch.device("cpu"))
    assert forward["cuda_forward_s_casmvsnet_64x96_n2"] > 0 and forward["cuda_peak_mb_casmvsnet_64x96_n2"] is None
    training = gpu._training(torch.device("cpu"), 64, 96, steps=1)
    assert training["cuda_train_it_per_s_dtu_64x96_b2"] > 0


def test_benchmarks_that_take_shared_work_get_one_folder(results_files, monkeypatch):
    seen = []

    def takes(shared_work):
        assert shared_work.is_dir()
        seen.append(shared_work)
        return {"s_s": 1.0}

    _fake(monkeypatch, "fake_a", takes)
    _fake(monkeypatch, "fake_b", takes)
    _fake(monkeypatch, "fake_c", lambda: {"c_s": 2.0})
    assert bench_run.main(["fake_a", "fake_b", "fake_c"]) == 0
    assert len(seen) == 2 and seen[0] == seen[1] and not seen[0].exists()
