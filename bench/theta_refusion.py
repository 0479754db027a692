"""``theta_refusion_ms_512x640``: re-fusing one view's depth for a new θ from cached volumes already in memory.

8 planes at 512×640 (the last stage), float32, random probabilities and distances; timed:
:func:`ramvsnet.pointcloud.refusion.refuse_depth` (median of 20 calls after a warm-up).
"""

from __future__ import annotations

import json
import statistics
import time

import torch

from ramvsnet.pointcloud.refusion import refuse_depth


def run() -> dict[str, float]:
    torch.set_num_threads(2)
    gen = torch.Generator().manual_seed(0)
    d, h, w = 8, 512, 640
    prob = torch.softmax(torch.randn(d, h, w, generator=gen), dim=0)
    sdf = torch.tanh(torch.randn(d, h, w, generator=gen))
    hypo = 500 + torch.arange(d, dtype=torch.float32).view(d, 1, 1) * 2.5 + torch.rand(1, h, w, generator=gen)
    refuse_depth(prob, sdf, hypo, 0.2)
    times = []
    for i in range(20):
        start = time.perf_counter()
        refuse_depth(prob, sdf, hypo, 0.1 + 0.04 * i)
        times.append(time.perf_counter() - start)
    return {"theta_refusion_ms_512x640": round(1000 * statistics.median(times), 3)}


if __name__ == "__main__":
    print(json.dumps(run()))
