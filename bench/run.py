"""Runs every benchmark under ``bench/`` and writes ``bench/results.json``.

Each benchmark module exposes ``run() -> dict[str, float]``. The merged result is one flat JSON object with numbers
only, plus the strings ``machine`` and ``torch``. A benchmark that is missing or fails is reported on
stderr and left out; the others still run. ``python -m bench.run [name ...]`` runs a subset and merges it into the
existing file. A key that could not be measured is absent, never zero or stale: a benchmark may return None (or a
non-finite number) for a key it could not measure, which is then dropped with the reason on stderr, and a failing
benchmark's keys from an earlier run are removed (``bench/results_sources.json`` records which benchmark wrote each
key). A benchmark whose ``run`` takes ``shared_work`` gets one folder for the whole call, so what two benchmarks both
need is made once: ``mesh_command`` and ``mesh_quality`` share the seed-1234 scene's fused run.
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import os
import platform
import sys
import tempfile
import time
import traceback
from pathlib import Path

import torch

from ramvsnet.io.atomic import atomic_path

BENCHMARKS = ("forward", "reference_forward", "arithmetic_floor", "forward_scaling", "commands", "warping", "sdf_gt",
              "synth", "fuse", "theta_refusion", "theta_latency", "record", "train", "ablation", "fallback_points",
              "fuse_command", "mesh_command", "mesh_quality", "large_view", "plane_counts", "feature_reuse", "upscale",
              "gpu")
#: The keys that hold text (the rest are numbers): the CUDA device's name from ``bench.gpu``.
TEXT_KEYS = ("cuda_device",)
RESULTS = Path(__file__).with_name("results.json")
SOURCES = Path(__file__).with_name("results_sources.json")


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def main(names: list[str]) -> int:
    from ramvsnet.runtime import tune_allocator

    tune_allocator()  # the in-process benchmarks run as the console script runs its commands
    results: dict[str, object] = {}
    sources: dict[str, str] = {}
    if names and RESULTS.exists():
        results.update(json.loads(RESULTS.read_text()))
        if SOURCES.exists():
            sources.update(json.loads(SOURCES.read_text()))
    failed = []
    shared = tempfile.TemporaryDirectory(prefix="ramvsnet-bench-")  # removed after the loop, or at exit
    for name in names or BENCHMARKS:
        try:
            module = importlib.import_module(f"bench.{name}")
        except ModuleNotFoundError as error:
            if error.name == f"bench.{name}":
                print(f"bench: {name}: not written yet, skipped", file=sys.stderr)
                continue
            raise
        start = time.perf_counter()
        try:
            takes_shared = "shared_work" in inspect.signature(module.run).parameters
            figures = module.run(shared_work=Path(shared.name)) if takes_shared else module.run()
        except Exception:  # a failing benchmark must not hide the others
            traceback.print_exc()
            failed.append(name)
            stale = [key for key, source in sources.items() if source == name]
            for key in stale:
                results.pop(key, None)
                sources.pop(key)
            if stale:
                print(f"bench: {name}: failed; its {len(stale)} earlier keys removed", file=sys.stderr)
            continue
        print(f"bench: {name}: {json.dumps(figures)} ({time.perf_counter() - start:.1f} s)", file=sys.stderr)
        for key, value in figures.items():
            if isinstance(value, str) and key in TEXT_KEYS:
                results[key] = value
                sources[key] = name
                continue
            if value is None or not math.isfinite(float(value)):
                print(f"bench: {name}: {key} not measured ({value!r}); left out", file=sys.stderr)
                results.pop(key, None)
                sources.pop(key, None)
                continue
            results[key] = float(value)
            sources[key] = name
    shared.cleanup()
    results["machine"] = machine_description()
    results["torch"] = torch.__version__
    with atomic_path(RESULTS) as tmp:
        tmp.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    with atomic_path(SOURCES) as tmp:
        tmp.write_text(json.dumps(sources, indent=2, sort_keys=True) + "\n")
    print(json.dumps(results, indent=2, sort_keys=True))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
