"""A tiny RA-MVSNet overfits one plane sample on the CPU: the training loss falls at least 10×."""

from __future__ import annotations

import torch

from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.supervision.losses import LossConfig, mvs_loss
from tests.models.helpers import plane_batch, tiny_config


def test_tiny_model_overfits_one_sample():
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the test-suite budget is one core
    try:
        _overfit()
    finally:
        torch.set_num_threads(threads)


def _overfit():
    batch = plane_batch(views=3, height=64, width=96, depth=560.0)  # off the middle of [448, 672]
    model = CascadeMVSNet(tiny_config())
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        optimiser.zero_grad()
        loss = mvs_loss(model.forward_batch(batch), batch, LossConfig(), distance_enabled=True)
        loss.total.backward()
        optimiser.step()
        losses.append(float(loss.total.detach()))
        if losses[-1] < losses[0] / 20:
            break
    assert min(losses[-3:]) < losses[0] / 10, losses

    # With trained (peaked) probabilities, bf16 inference must stay close to float32. θ = 1 (plain expectation):
    # θ-fusion itself flips planes whose |S| sits at the threshold, which is not a precision defect.
    model.eval()
    with torch.inference_mode():
        model.inference_precision = "fp32"
        ref = model.forward_batch(batch, theta=1.0)
        model.inference_precision = "bf16"
        low = model.forward_batch(batch, theta=1.0)
    for a, b in zip(ref.stages, low.stages):
        diff = (a.depth - b.depth).abs()
        assert float(diff.mean()) < 0.05 * float(a.interval), (a.stage, float(diff.mean()), float(a.interval))
