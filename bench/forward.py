"""Inference time and peak memory of one reference view: RA-MVSNet vs CasMVSNet at 512×640, N = 5, 48/32/8 planes.

Method:

- Inputs: a synthetic DTU-like rig (5 cameras 50 mm apart on a line, looking at a scene at 425–935 mm, f = 800 px at
  640 px width), random images; random-initialised weights (timing and memory do not depend on the values).
- Both models are in eval mode under ``torch.inference_mode`` with the default ``inference_precision = "auto"``
  (bf16 autocast on CPUs with native bf16) and the allocator tuned (``ramvsnet.runtime.tune_allocator``), as
  ``ramvsnet infer`` runs them.
- Also timed: RA-MVSNet and CasMVSNet on the path before the native kernels (``forward_s_<model>_unfused_…``:
  chunked torch/OpenCV cost volumes, torch's own conv dispatch), so that ``ratio_time_<model>_unfused_over_fused``
  is the speed-up of ``fused_cost.py`` and ``native_conv.py`` on this machine, measured in one run.
- Time: each group of forwards runs in its own subprocess, which builds the group's models, runs one warm-up
  forward each, then alternates them for ``REPEATS`` (5) timed forwards each; the figure is the median per model.
  Alternating keeps slow phases of a shared machine from favouring one model, so a ratio within a group is more
  stable than either time. The groups (``TIME_GROUPS``): the three models (the headline ``forward_s_<model>``
  figures and ``ratio_time_ra_over_cas``), each model with its unfused path, each with its row tiles. They are
  kept apart because interleaving a model with the memory-hungry unfused path slowed the model's own next forward
  by about 14 % on the EPYC VM (2026-12-22: CasMVSNet 1.26 s alone, 1.44 s alternating with every variant), which
  is not what a user's ``infer``, running one model view after view, waits for.
- Also timed: RA-MVSNet with the weighted-mean view aggregation (``adaptive_normalization="weights"``,
  ``ramvsnet_weighted``) against eq. (3), and the same on the torch cost path it took before the fused kernel
  computed it (``ramvsnet_weighted_torch_cost``: fast plan, native convs, ``fused=False``), alternating in one
  process: ``ratio_time_weighted_over_eq3`` is what the weighted mean costs now, and
  ``ratio_time_weighted_torch_cost_over_fused`` the kernel's speed-up for it.
- Peak memory: a fresh subprocess per model (nothing cached from another model). It builds the model and inputs,
  reads VmRSS, resets the kernel's peak-RSS counter (``echo 5 > /proc/self/clear_refs``), runs one forward and
  reads VmHWM; the figure is VmHWM − VmRSS before the forward, in MiB (2²⁰ bytes), the median over
  ``MEMORY_REPEATS`` (5) such processes, and ``peak_mb_max_<model>_…`` the largest of them, the figure to plan a
  machine by. At two threads single runs scatter, because the order in which the threads' allocations reach glibc
  sets the heap's layout (at one thread every process gives the same figure; bench/RESULTS.md, round 12): by up to
  60 MiB before the feature pass ran under ``ramvsnet.runtime.large_blocks_mapped`` (2026-12-23), and since then
  most processes within 25 MiB, with about one in six to eight some 75 MiB above. The figure is what the forward
  itself adds,
  without the Python/torch runtime, the weights or the inputs. Where clear_refs is not writable it falls back to
  ``ru_maxrss`` minus the RSS before (an upper bound including the start-up).

``python -m bench.forward`` prints the JSON; ``run()`` returns the dict (``bench/run.py`` merges it).

Where the time goes (AMD EPYC, 2 cores, no native bf16, so float32; torch.profiler at one thread, 2026-12-19):
CasMVSNet ≈ 3.0 CPU-s timed (under the profiler, whose overhead inflates small ops, its parts add to ≈ 4.5):
the 3D U-Nets through oneDNN 2.0 s (conv + ReLU 1.7 s, transposed 0.3 s), the feature
pyramid and the heads 1.2 s, the fused cost volumes ≈ 1.0 s (``_fused_cost.c``; not in the profiler's table), the
rest (upsampling, adds, softmax) ≈ 0.3 s. RA-MVSNet adds the adaptive aggregation (≈ +1 s over the variance) and
the distance head (folded into the probability head's conv). Before the native kernels (``_unfused``) the same
forward spent 1.6 s more building cost volumes and 1.5 s more in ``slow_conv3d`` / ``slow_conv_transpose3d``.
Since then (2026-12-20, night) the heads' convs run on their own kernel (``head_conv.py``): at one thread
0.48 → 0.20 CPU-s for RA-MVSNet's three two-output heads, about 0.45 → 0.15 for CasMVSNet's one-output ones.
On the Xeon with AMX-bf16 (2026-12-15, before the kernels) the U-Nets ran in bf16 in 0.31 s and the cost volumes
took 2.46 s of a 3.4 s single-thread forward. Since 2026-12-22 (third session) the pyramid's finest output skips
its 32-channel full-resolution map (``fpn.finest_output``; the level had taken 0.27 s of a 1.6 s forward with
the allocator untuned) and the adaptive kernel's sigmoid is vectorised (0.84–0.87× that kernel).
"""

from __future__ import annotations

import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

HEIGHT, WIDTH, VIEWS = 512, 640, 5
#: Hypothesis planes per stage of the timed forward: the setting of the speed issue's measurements (the reference
#: CasMVSNet's 4.75 s was taken at 48/32/8). ``ramvsnet infer`` derives stage 1 from the depth range instead.
PLANES = (48, 32, 8)
REPEATS = 5
MEMORY_REPEATS = 5
#: ``casdist`` is the baseline plus the distance branch and θ-fusion only (variance aggregation): the cost of the
#: distance branch alone, next to the full RA-MVSNet (which also has the adaptive aggregation).
MODELS = ("ramvsnet", "casmvsnet", "casdist")
#: Models also timed on the path before the native kernels (``_unfused``), alternating in the same process, so that
#: the speed-up is measured on one machine in one run (``ratio_time_<model>_unfused_over_fused``).
UNFUSED = ("ramvsnet", "casmvsnet")
#: Models also run with ``stage_memory_mb = TILED_STAGE_MB`` (``<model>_tiled``: stages in row tiles with halos,
#: ``ramvsnet/models/tiling.py``), timed alternating in the same process and measured in fresh processes as the
#: others, so that ``ratio_time_<model>_tiled_over_whole`` and ``ratio_mem_<model>_tiled_over_whole`` are the
#: price and the gain of ``infer --stage-memory-mb TILED_STAGE_MB`` on this machine.
TILED = ("ramvsnet", "casmvsnet")
TILED_STAGE_MB = 256.0
_SUFFIX = f"{HEIGHT}x{WIDTH}_n{VIEWS}"


def make_inputs(height: int = HEIGHT, width: int = WIDTH, views: int = VIEWS, batch: int = 1
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(images, intrinsics, extrinsics, depth_min, depth_max) of a synthetic rig; see the module docstring."""
    gen = torch.Generator().manual_seed(0)
    images = torch.rand(batch, views, 3, height, width, generator=gen)
    f = 800.0 * width / 640.0
    k = torch.tensor([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    intrinsics = k.expand(batch, views, 3, 3).clone()
    extrinsics = torch.eye(4).expand(batch, views, 4, 4).clone()
    for v in range(views):
        offset = (v - (views - 1) / 2) * 50.0
        angle = math.atan2(offset, 680.0)  # turn towards the scene centre at 680 mm
        c, s = math.cos(angle), math.sin(angle)
        rot = torch.tensor([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
        centre = torch.tensor([offset, 0.0, 0.0])
        extrinsics[:, v, :3, :3] = rot
        extrinsics[:, v, :3, 3] = -rot @ centre
    depth_min = torch.full((batch,), 425.0)
    depth_max = torch.full((batch,), 935.0)
    return images, intrinsics, extrinsics, depth_min, depth_max


def build(name: str, planes: tuple[int, int, int] = PLANES):
    """One of MODELS or ``ramvsnet_weighted``, random-initialised (seed 0), in eval mode; ``<model>_tiled`` with
    ``stage_memory_mb``."""
    from ramvsnet.models.cascade import CascadeMVSNet
    from ramvsnet.models.config import ModelConfig

    if name.endswith("_tiled"):
        model = build(name.removesuffix("_tiled"), planes)
        model.stage_memory_mb = TILED_STAGE_MB
        return model
    torch.manual_seed(0)
    configs = {"ramvsnet": ModelConfig.ramvsnet(num_hypotheses=planes),
               "ramvsnet_weighted": ModelConfig.ramvsnet(num_hypotheses=planes, adaptive_normalization="weights"),
               "casmvsnet": ModelConfig.casmvsnet(num_hypotheses=planes),
               "casdist": ModelConfig.casmvsnet(distance_branch=True, fusion=True, num_hypotheses=planes)}
    config = configs[name]
    return CascadeMVSNet(config).eval()


def _status_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"{field} not in /proc/self/status")


def forward_peak_mib(forward) -> float:
    """MiB that one call of ``forward()`` (under inference mode) adds to this process's peak RSS (module
    docstring: VmHWM after resetting it, or ``ru_maxrss`` where clear_refs is not writable)."""
    before = _status_kib("VmRSS")
    try:
        Path("/proc/self/clear_refs").write_text("5")
        reset = True
    except OSError:
        reset = False
    with torch.inference_mode():
        out = forward()
    peak = _status_kib("VmHWM") if reset else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    del out
    return (peak - before) / 1024.0


def _worker_memory(name: str) -> dict[str, float]:
    model = build(name)
    inputs = make_inputs()
    return {f"peak_mb_{name}_{_SUFFIX}": forward_peak_mib(lambda: model(*inputs))}


def _unfused(model):
    """A forward on the fast path as it was before the native kernels: chunked torch/OpenCV cost volumes and
    torch's own conv dispatch (``native_conv`` off)."""
    from ramvsnet.models import native_conv
    from ramvsnet.models.execution import ExecutionPlan

    def forward(*inputs):
        with native_conv.torch_dispatch():
            return model(*inputs, plan=ExecutionPlan.fast("cpu", precision=model.inference_precision, fused=False))

    return forward


def _torch_cost(model):
    """A forward on today's fast path but for the cost volumes, which take the torch path (``fused=False``): what a
    weighted-mean RA-MVSNet ran before ``_fused_cost.c`` computed its normalisation."""
    from ramvsnet.models.execution import ExecutionPlan

    def forward(*inputs):
        return model(*inputs, plan=ExecutionPlan.fast("cpu", precision=model.inference_precision, fused=False))

    return forward


#: The forwards timed together in one process (see the module docstring): name → the runs it alternates.
TIME_GROUPS = {"models": MODELS,
               "unfused": tuple(f"{m}{suffix}" for m in UNFUSED for suffix in ("", "_unfused")),
               "tiled": tuple(f"{m}{suffix}" for m in TILED for suffix in ("", "_tiled")),
               "weighted": ("ramvsnet", "ramvsnet_weighted", "ramvsnet_weighted_torch_cost")}


def _run_of(name: str):
    """The forward callable timed as ``name`` (a model, ``<model>_unfused``, ``<model>_torch_cost`` or
    ``<model>_tiled``)."""
    if name.endswith("_unfused"):
        return _unfused(build(name.removesuffix("_unfused")))
    if name.endswith("_torch_cost"):
        return _torch_cost(build(name.removesuffix("_torch_cost")))
    return build(name)


def median_forward_seconds(runs: dict[str, Callable[..., object]], inputs: tuple[torch.Tensor, ...],
                           repeats: int = REPEATS) -> dict[str, float]:
    """Median wall seconds of each of ``runs`` on ``inputs`` under inference mode: one warm-up forward each, then
    ``repeats`` rounds that alternate the runs; keyed as ``runs``."""
    times: dict[str, list[float]] = {name: [] for name in runs}
    with torch.inference_mode():
        for name in runs:  # warm-up: oneDNN primitive creation, allocator
            runs[name](*inputs)
        for _ in range(repeats):
            for name in runs:
                start = time.perf_counter()
                runs[name](*inputs)
                times[name].append(time.perf_counter() - start)
    return {name: statistics.median(times[name]) for name in runs}


def _worker_time(group: str) -> dict[str, float]:
    """Median forward seconds of each run of ``TIME_GROUPS[group]``, alternating, keyed by run name."""
    return median_forward_seconds({name: _run_of(name) for name in TIME_GROUPS[group]}, make_inputs())


def spawn_worker(module: str, *args: str) -> dict[str, float]:
    """``python -m MODULE --worker ARGS`` in a fresh process from the repository root; its last stdout line as JSON."""
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-m", module, "--worker", *args], cwd=root, env=env,
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{module} worker {args} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _spawn(*args: str) -> dict[str, float]:
    return spawn_worker("bench.forward", *args)


def run() -> dict[str, float]:
    """The models' forward time (s) and peak memory (MiB) at 512×640, N = 5, and the ratios to the baseline."""
    results: dict[str, float] = {}
    headline = _spawn("time", "models")
    results.update({f"forward_s_{name}_{_SUFFIX}": headline[name] for name in MODELS})
    unfused, tiled = _spawn("time", "unfused"), _spawn("time", "tiled")
    weighted = _spawn("time", "weighted")
    for name in ("ramvsnet_weighted", "ramvsnet_weighted_torch_cost"):
        results[f"forward_s_{name}_{_SUFFIX}"] = weighted[name]
    results["ratio_time_weighted_over_eq3"] = weighted["ramvsnet_weighted"] / weighted["ramvsnet"]
    results["ratio_time_weighted_torch_cost_over_fused"] = (weighted["ramvsnet_weighted_torch_cost"]
                                                            / weighted["ramvsnet_weighted"])
    for name in UNFUSED:
        results[f"forward_s_{name}_unfused_{_SUFFIX}"] = unfused[f"{name}_unfused"]
        results[f"ratio_time_{name}_unfused_over_fused"] = unfused[f"{name}_unfused"] / unfused[name]
    for name in TILED:
        results[f"forward_s_{name}_tiled_{_SUFFIX}"] = tiled[f"{name}_tiled"]
        results[f"ratio_time_{name}_tiled_over_whole"] = tiled[f"{name}_tiled"] / tiled[name]
    for name in (*MODELS, *(f"{m}_tiled" for m in TILED)):  # RSS peaks vary by tens of MB between processes
        key = f"peak_mb_{name}_{_SUFFIX}"
        peaks = [_spawn("memory", name)[key] for _ in range(MEMORY_REPEATS)]
        results[key] = statistics.median(peaks)
        results[f"peak_mb_max_{name}_{_SUFFIX}"] = max(peaks)
    results["ratio_time_ra_over_cas"] = (results[f"forward_s_ramvsnet_{_SUFFIX}"]
                                         / results[f"forward_s_casmvsnet_{_SUFFIX}"])
    results["ratio_mem_ra_over_cas"] = (results[f"peak_mb_ramvsnet_{_SUFFIX}"]
                                        / results[f"peak_mb_casmvsnet_{_SUFFIX}"])
    for name in TILED:
        results[f"ratio_mem_{name}_tiled_over_whole"] = (results[f"peak_mb_{name}_tiled_{_SUFFIX}"]
                                                         / results[f"peak_mb_{name}_{_SUFFIX}"])
    results["ratio_time_distance_branch_over_cas"] = (results[f"forward_s_casdist_{_SUFFIX}"]
                                                      / results[f"forward_s_casmvsnet_{_SUFFIX}"])
    results["ratio_mem_distance_branch_over_cas"] = (results[f"peak_mb_casdist_{_SUFFIX}"]
                                                     / results[f"peak_mb_casmvsnet_{_SUFFIX}"])
    return results


def worker_main(argv: list[str], run_all, worker) -> int:
    """The command line of a benchmark with worker processes: ``--worker ARGS`` prints ``worker(ARGS)`` as one JSON
    line, with the allocator tuned as the console script does (for every model alike); no arguments print
    ``run_all()`` as indented JSON."""
    if argv[:1] == ["--worker"]:
        from ramvsnet.runtime import tune_allocator

        tune_allocator()
        print(json.dumps(worker(argv[1:])))
        return 0
    print(json.dumps(run_all(), indent=2, sort_keys=True))
    return 0


def main(argv: list[str]) -> int:
    return worker_main(argv, run, lambda args: _worker_time(args[1]) if args[0] == "time" else _worker_memory(args[1]))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
