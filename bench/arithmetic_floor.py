"""How far the forward is from this CPU's arithmetic floor: its multiply-adds counted, the CPU's float32 peak
measured, both in one run.

Issue 15's 0.95 s target for ``casmvsnet`` at 512×640, N = 5, 48/32/8 is 5× the reference's time on the machine the
issue was measured on (a Xeon with AVX-512 and AMX, where the issue puts the float32 floor at about 0.4 s). Whether a
time is reachable on another CPU depends on how much arithmetic the forward is and how fast that CPU multiplies, so
this benchmark measures both instead of guessing:

- **Work.** ``torch.utils.flop_counter.FlopCounterMode`` counts the convolutions' and matrix products' FLOPs
  (a multiply-add counts 2) of one forward on the torch-dispatch path (``bench.forward._unfused``: the same layers
  and shapes as the fast path, whose native kernels the counter cannot see). Element-wise work (cost-volume
  variance, softmax, upsampling) is not counted: the floor is a lower bound.
- **Peak.** A 2048×2048×2048 float32 matrix product (``torch.mm``, oneDNN/MKL sgemm), the fastest dense kernel
  on the CPU: the median GFLOP/s of ``REPEATS`` products at torch's thread count (all cores, as the forward
  runs) and at one thread.
- **Floor** = work / peak at all threads: no forward that does this arithmetic in float32 can be faster on this
  machine. The forward itself is timed in the same process (``bench.forward``'s settings, median of
  ``REPEATS``), so ``ratio_time_over_floor_<model>`` (≥ 1) says how much of the remaining time any kernel work
  could still win.

Keys (``_512x640_n5``): ``forward_gflop_<model>``, ``forward_floor_s_<model>``, ``forward_s_<model>_vs_floor``
(the forward timed here), ``ratio_time_over_floor_<model>``, and ``sgemm_gflops_all_threads``,
``sgemm_gflops_one_thread``, ``sgemm_threads``.
``python -m bench.arithmetic_floor`` prints the JSON.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable

import torch

from bench.forward import HEIGHT, VIEWS, WIDTH, _unfused, build, make_inputs, median_forward_seconds

MODELS = ("casmvsnet", "ramvsnet")
REPEATS = 5
SGEMM_SIZE = 2048
_SUFFIX = f"{HEIGHT}x{WIDTH}_n{VIEWS}"


def count_gflop(forward: Callable[..., object], *inputs: torch.Tensor) -> float:
    """GFLOP (10⁹; a multiply-add = 2) of the convolutions and matrix products of one ``forward(*inputs)``."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with torch.inference_mode(), counter:
        forward(*inputs)
    return counter.get_total_flops() / 1e9


def sgemm_gflops(threads: int, size: int = SGEMM_SIZE, repeats: int = REPEATS) -> float:
    """Median GFLOP/s of a (size × size) @ (size × size) float32 product at ``threads`` threads (wall time)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        gen = torch.Generator().manual_seed(0)
        a = torch.rand(size, size, generator=gen)
        b = torch.rand(size, size, generator=gen)
        out = torch.empty(size, size)
        torch.mm(a, b, out=out)  # warm-up
        rates = []
        for _ in range(repeats):
            start = time.perf_counter()
            torch.mm(a, b, out=out)
            rates.append(2.0 * size**3 / (time.perf_counter() - start) / 1e9)
        return statistics.median(rates)
    finally:
        torch.set_num_threads(previous)


def run() -> dict[str, float]:
    from ramvsnet.runtime import tune_allocator

    tune_allocator()
    threads = torch.get_num_threads()
    results: dict[str, float] = {"sgemm_threads": float(threads),
                                 "sgemm_gflops_one_thread": sgemm_gflops(1),
                                 "sgemm_gflops_all_threads": sgemm_gflops(threads)}
    inputs = make_inputs()
    for name in MODELS:
        model = build(name)
        gflop = count_gflop(_unfused(model), *inputs)
        forward = median_forward_seconds({name: model}, inputs, REPEATS)[name]
        floor = gflop / results["sgemm_gflops_all_threads"]
        results[f"forward_gflop_{name}_{_SUFFIX}"] = gflop
        results[f"forward_floor_s_{name}_{_SUFFIX}"] = floor
        results[f"forward_s_{name}_vs_floor_{_SUFFIX}"] = forward
        results[f"ratio_time_over_floor_{name}_{_SUFFIX}"] = forward / floor
    return results


if __name__ == "__main__":
    print(json.dumps(run(), indent=2, sort_keys=True))
