"""Micro-benchmark of :func:`ramvsnet.geometry.warping.homography_warp` at the paper's stage-1 size.

Method: one source view, features (1, 32, 128, 160) (1/4 of 512×640), 64 hypotheses, random cameras of a
DTU-like rig (f = 200 px at 1/4 scale, 50 mm baseline, depths 425–935 mm), float32 on the CPU. One warm-up call,
then the median of ``REPEATS`` timed calls under ``torch.inference_mode``. ``warp_stage1_output_mib`` is the size
of the returned feature volume; ``warp_stage1_extra_mib`` the size of the geometry intermediates (rotated rays,
projected points, sampling grid, mask), which is what the implementation adds on top of the output.
"""

from __future__ import annotations

import statistics
import time

import torch

from ramvsnet.geometry.hypotheses import stage1_hypotheses
from ramvsnet.geometry.warping import homography_warp

REPEATS = 5
B, C, D, H, W = 1, 32, 64, 128, 160


def _inputs() -> tuple[torch.Tensor, ...]:
    gen = torch.Generator().manual_seed(0)
    feats = torch.randn(B, C, H, W, generator=gen)
    k = torch.tensor([[[200.0, 0.0, W / 2 - 0.5], [0.0, 200.0, H / 2 - 0.5], [0.0, 0.0, 1.0]]])
    e_ref = torch.eye(4)[None]
    e_src = torch.eye(4)[None].clone()
    e_src[0, 0, 3] = -50.0
    hyps = stage1_hypotheses(torch.tensor([425.0]), torch.tensor([935.0]), D, H, W)
    return feats, k, e_src, k, e_ref, hyps


def run() -> dict[str, float]:
    args = _inputs()
    times = []
    with torch.inference_mode():
        homography_warp(*args)
        for _ in range(REPEATS):
            start = time.perf_counter()
            out = homography_warp(*args)
            times.append(time.perf_counter() - start)
    n = B * D * H * W
    extra_floats = 3 * B * H * W + 3 * n + 2 * n + 2 * n + 2 * n  # rays, points, uv, clamped uv, grid
    return {
        "warp_stage1_ms": 1000.0 * statistics.median(times),
        "warp_stage1_output_mib": out.features.numel() * 4 / 2**20,
        "warp_stage1_extra_mib": (extra_floats * 4 + n) / 2**20,
        "warp_stage1_valid_fraction": out.valid.float().mean().item(),
    }


if __name__ == "__main__":
    print(run())
