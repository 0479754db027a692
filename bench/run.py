"""Runs every benchmark under ``bench/`` and writes ``bench/results.json``.

Each benchmark module exposes ``run() -> dict[str, float]``. The merged result is one flat JSON object with numbers
only, plus the strings ``machine`` and ``torch`` (CONTRACTS.md). A benchmark that is missing or fails is reported on
stderr and left out; the others still run. ``python -m bench.run [name ...]`` runs a subset and merges it into the
existing file.
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import sys
import time
import traceback
from pathlib import Path

import torch

from ramvsnet.io.atomic import atomic_path

BENCHMARKS = ("forward", "warping", "sdf_gt", "synth", "fuse", "theta_refusion", "theta_latency", "record", "train",
              "ablation")
RESULTS = Path(__file__).with_name("results.json")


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
    results: dict[str, object] = {}
    if names and RESULTS.exists():
        results.update(json.loads(RESULTS.read_text()))
    failed = []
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
            figures = module.run()
        except Exception:  # a failing benchmark must not hide the others
            traceback.print_exc()
            failed.append(name)
            continue
        print(f"bench: {name}: {json.dumps(figures)} ({time.perf_counter() - start:.1f} s)", file=sys.stderr)
        results.update({key: float(value) for key, value in figures.items()})
    results["machine"] = machine_description()
    results["torch"] = torch.__version__
    with atomic_path(RESULTS) as tmp:
        tmp.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    print(json.dumps(results, indent=2, sort_keys=True))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
