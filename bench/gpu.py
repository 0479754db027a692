"""GPU figures (issues 11 and 15): forward time and peak CUDA memory at the paper's test sizes, and AMP training.

Run on a machine with a CUDA device (``python -m bench.gpu``, or ``python -m bench.run gpu`` to merge the keys).
Where ``torch.cuda.is_available()`` is False it measures nothing, touches no other CUDA call, and returns no keys
(the reason on stderr), so ``bench/run.py`` leaves every ``cuda_`` key absent rather than zero or stale.

Method, on ``cuda:0``:

- Forward: the rig and random-initialised models of ``bench.forward`` (eval mode, ``torch.inference_mode``, the
  default precision: bf16 autocast only on CPUs, so float32 here unless ``inference_precision`` says otherwise),
  64/32/8 planes (the paper's), at 864×1152 with N = 5 views (the paper's DTU test setting) and 1024×1920 with
  N = 11 (its Tanks-and-Temples setting). One warm-up, then :data:`REPEATS` forwards, each timed between
  ``torch.cuda.synchronize()`` calls; the figure is the median. Peak memory: ``torch.cuda.max_memory_allocated``
  over one forward after ``reset_peak_memory_stats``, MiB, against the paper's 8.6 GB (DTU training) and 10.5 GB.
  Keys ``cuda_forward_s_{model}_{H}x{W}_n{N}`` and ``cuda_peak_mb_{model}_{H}x{W}_n{N}``.
- Training: the ``dtu`` preset's model and loss on random 512×640 batches (batch 2, N = 5, GT depth a plane
  inside the range), AMP as the preset resolves it on CUDA (bf16 where supported, else fp16 with a GradScaler),
  :data:`TRAIN_STEPS` optimiser steps after two warm-up steps: ``cuda_train_it_per_s_dtu_512x640_b2`` and
  ``cuda_train_peak_mb_dtu_512x640_b2`` (the paper: 8.6 GB).
- ``cuda_device`` names the device (a string; ``bench/run.py`` keeps it beside ``machine``).
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import torch

REPEATS = 5
TRAIN_STEPS = 20
SETTINGS = ((864, 1152, 5), (1024, 1920, 11))
MODELS = ("casmvsnet", "ramvsnet")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _reset_peak(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)


def _peak_mb(device: torch.device) -> float | None:
    """Peak CUDA memory since the last reset, MiB (None off CUDA: the key is then left out)."""
    return torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None


def _forward(name: str, height: int, width: int, views: int, device: torch.device) -> dict[str, float | None]:
    from bench.forward import build, make_inputs

    model = build(name, (64, 32, 8)).to(device)
    inputs = [t.to(device) for t in make_inputs(height, width, views)]
    key = f"{name}_{height}x{width}_n{views}"
    times = []
    with torch.inference_mode():
        model(*inputs)
        for _ in range(REPEATS):
            _sync(device)
            start = time.perf_counter()
            model(*inputs)
            _sync(device)
            times.append(time.perf_counter() - start)
        _reset_peak(device)
        model(*inputs)
        peak = _peak_mb(device)
    return {f"cuda_forward_s_{key}": statistics.median(times), f"cuda_peak_mb_{key}": peak}


def _training(device: torch.device, height: int = 512, width: int = 640, steps: int = TRAIN_STEPS
              ) -> dict[str, float | None]:
    from bench.forward import make_inputs
    from ramvsnet.data.batch import MVSBatch
    from ramvsnet.models.cascade import CascadeMVSNet
    from ramvsnet.training.distributed import DistributedContext
    from ramvsnet.training.precision import resolve_precision
    from ramvsnet.training.presets import build_model_config, get_preset
    from ramvsnet.training.step import optimisation_step

    preset = get_preset("dtu")
    torch.manual_seed(0)
    model = CascadeMVSNet(build_model_config("ramvsnet", preset)).to(device).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=preset.train.lr)
    precision = resolve_precision(preset.train.amp, device)
    images, k, e, d_min, d_max = (t.to(device) for t in make_inputs(height, width, 5, batch=2))
    depth = torch.full((2, height, width), 680.0, device=device)
    batch = MVSBatch(images=images, intrinsics=k, extrinsics=e, depth_min=d_min, depth_max=d_max, depth_gt=depth,
                     mask=torch.ones_like(depth, dtype=torch.bool))
    scaler = precision.scaler()
    ctx = DistributedContext(device=device)
    for _ in range(2):
        optimisation_step(model, optimizer, [batch], preset.train.loss, True, precision, scaler, ctx)
    _sync(device)
    _reset_peak(device)
    start = time.perf_counter()
    for _ in range(steps):
        optimisation_step(model, optimizer, [batch], preset.train.loss, True, precision, scaler, ctx)
    _sync(device)
    elapsed = time.perf_counter() - start
    key = f"dtu_{height}x{width}_b2"
    return {f"cuda_train_it_per_s_{key}": steps / elapsed, f"cuda_train_peak_mb_{key}": _peak_mb(device)}


def run() -> dict[str, object]:
    if not torch.cuda.is_available():
        print("bench.gpu: no CUDA device; nothing measured (the cuda_ keys stay absent)", file=sys.stderr)
        return {}
    device = torch.device("cuda", 0)
    out: dict[str, object] = {"cuda_device": torch.cuda.get_device_name(device)}
    for name in MODELS:
        for height, width, views in SETTINGS:
            out.update(_forward(name, height, width, views, device))
    out.update(_training(device))
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2, sort_keys=True))
