"""How inference time and memory grow with image size: 512×640, 864×1152 (DTU's test size) and 1600×1200, N = 5.

Method:

- The rig, inputs and models of ``bench.forward`` (random images, random-initialised weights, eval mode,
  ``torch.inference_mode``, the default fast path with bf16 autocast where the CPU has it), 48/32/8 planes at every
  size, so the work per pixel is the same and any growth is the implementation's.
- Time: one fresh subprocess per (model, size) builds the model and inputs, runs one warm-up forward, then
  ``REPEATS`` (3) timed forwards (median).
- Memory: another fresh subprocess per (model, size) builds the model and inputs, resets the kernel's peak-RSS
  counter (``/proc/self/clear_refs``) and runs one forward, with no warm-up (the tuned allocator keeps a warm-up's
  memory, which would hide the forward's); the figure is VmHWM − VmRSS before it, MiB, as in ``bench.forward``.
- Keys: ``scaling_s_{model}_{H}x{W}`` (whole forward, s), ``scaling_us_per_px_{model}_{H}x{W}`` (that time per
  reference pixel, µs), ``scaling_peak_mb_{model}_{H}x{W}``, and for the two larger sizes
  ``ratio_time_per_px_{model}_{H}x{W}_over_512x640`` (target ≤ 1.2) and
  ``ratio_mem_per_px_{model}_{H}x{W}_over_512x640`` (1 = memory linear in pixels).

- Also, per :data:`TILED`, a model with ``stage_memory_mb`` (row tiles) at one size: its time, peak and their
  ratios to the whole forward there (``ratio_time_<model>_tiled<MiB>_over_whole_<H>x<W>``).

``python -m bench.forward_scaling`` prints the JSON; ``run()`` returns the dict (``bench/run.py`` merges it). A size
whose worker fails (for example out of memory) leaves its keys out, with the reason on stderr.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: 1600×1200 is padded to a multiple of 32 (1216 rows), as ``infer`` pads it; the figures are per padded pixel.
SIZES = ((512, 640), (864, 1152), (1216, 1600))
MODELS = ("casmvsnet", "ramvsnet")
REPEATS = 3
#: Also measured: (model, size, budget MiB) with ``stage_memory_mb`` set (row tiles, ``ramvsnet/models/tiling.py``),
#: keys ``scaling_{s,peak_mb}_{model}_tiled{budget}_{H}x{W}`` and their ratios to the whole forward at that size.
TILED = (("casmvsnet", 1216, 1600, 700),)


def _worker(what: str, name: str, height: int, width: int) -> dict[str, float]:
    import torch

    from bench.forward import _status_kib, build, make_inputs

    base, _, budget = name.partition("@")  # "<model>@<MiB>": the model with stage_memory_mb set
    model = build(base)
    model.stage_memory_mb = float(budget) if budget else None
    inputs = make_inputs(height, width)
    with torch.inference_mode():
        if what == "memory":
            before = _status_kib("VmRSS")
            Path("/proc/self/clear_refs").write_text("5")
            out = model(*inputs)
            peak = _status_kib("VmHWM")
            del out
            return {"peak_mb": (peak - before) / 1024.0}
        times = []
        model(*inputs)  # warm-up: oneDNN primitives for this size, allocator
        for _ in range(REPEATS):
            start = time.perf_counter()
            model(*inputs)
            times.append(time.perf_counter() - start)
    return {"s": statistics.median(times)}


def _spawn(what: str, name: str, height: int, width: int) -> dict[str, float] | None:
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-m", "bench.forward_scaling", "--worker", what, name, str(height),
                           str(width)],
                          cwd=root, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
        print(f"bench.forward_scaling: {name} at {height}x{width} failed: {tail[0]}", file=sys.stderr)
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run() -> dict[str, float]:
    results: dict[str, float] = {}
    for name in MODELS:
        per_size = {}
        for height, width in SIZES:
            timed, memory = _spawn("time", name, height, width), _spawn("memory", name, height, width)
            if timed is None or memory is None:
                continue
            measured = {**timed, **memory}
            size = f"{height}x{width}"
            per_size[(height, width)] = measured
            results[f"scaling_s_{name}_{size}"] = measured["s"]
            results[f"scaling_us_per_px_{name}_{size}"] = measured["s"] / (height * width) * 1e6
            results[f"scaling_peak_mb_{name}_{size}"] = measured["peak_mb"]
        base = per_size.get(SIZES[0])
        if base is None:
            continue
        base_px = SIZES[0][0] * SIZES[0][1]
        for (height, width), measured in per_size.items():
            if (height, width) == SIZES[0]:
                continue
            scale = height * width / base_px
            size = f"{height}x{width}"
            results[f"ratio_time_per_px_{name}_{size}_over_512x640"] = measured["s"] / scale / base["s"]
            results[f"ratio_mem_per_px_{name}_{size}_over_512x640"] = measured["peak_mb"] / scale / base["peak_mb"]
    for name, height, width, budget in TILED:
        size, label = f"{height}x{width}", f"{name}_tiled{budget}"
        timed, memory = (_spawn(what, f"{name}@{budget}", height, width) for what in ("time", "memory"))
        if timed is None or memory is None:
            continue
        results[f"scaling_s_{label}_{size}"] = timed["s"]
        results[f"scaling_peak_mb_{label}_{size}"] = memory["peak_mb"]
        if f"scaling_s_{name}_{size}" in results:
            results[f"ratio_time_{label}_over_whole_{size}"] = timed["s"] / results[f"scaling_s_{name}_{size}"]
            results[f"ratio_mem_{label}_over_whole_{size}"] = (memory["peak_mb"]
                                                               / results[f"scaling_peak_mb_{name}_{size}"])
    return results


def main(argv: list[str]) -> int:
    if argv[:1] == ["--worker"]:
        from ramvsnet.runtime import tune_allocator

        tune_allocator()  # as the console script does
        print(json.dumps(_worker(argv[1], argv[2], int(argv[3]), int(argv[4]))))
        return 0
    print(json.dumps(run(), indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
