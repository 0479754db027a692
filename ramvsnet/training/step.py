"""One optimiser step over this process's micro-batches, with the non-finite guard.

The guard: after each micro-batch's forward pass every rank checks its loss is finite and the ranks agree (one
all-reduce) before any backward pass, so all ranks skip together and DDP never waits on a rank that skipped. After
the backward passes the gradient norm is checked the same way (it is identical on all ranks after DDP's
all-reduce). A skipped step changes nothing: gradients are dropped and the BatchNorm running statistics, which
the forward pass already updated, are restored from a copy taken before it.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import torch
from torch import nn

from ramvsnet.data.batch import MVSBatch
from ramvsnet.supervision.losses import LossConfig, mvs_loss
from ramvsnet.training.distributed import DistributedContext, all_true
from ramvsnet.training.precision import Precision

__all__ = ["StepResult", "optimisation_step"]


@dataclass
class StepResult:
    """What one optimiser step did.

    Attributes:
        loss: mean total loss over the micro-batches of this process (nan when skipped on a non-finite loss).
        depth: per-stage mean depth L1, scene units (this process's micro-batches).
        distance: per-stage mean distance L1, or None when the term is off.
        grad_norm: total gradient norm before clipping (after unscaling), or nan.
        skipped: True when the update was not applied.
        reason: why it was skipped ("" when not).
    """

    loss: float
    depth: list[float]
    distance: list[float] | None
    grad_norm: float
    skipped: bool = False
    reason: str = ""


def _call(model: nn.Module, batch: MVSBatch):
    return model(batch.images, batch.intrinsics, batch.extrinsics, batch.depth_min, batch.depth_max)


def optimisation_step(model: nn.Module, optimizer: torch.optim.Optimizer, micro_batches: list[MVSBatch],
                      loss_config: LossConfig, distance_on: bool, precision: Precision,
                      scaler: torch.amp.GradScaler | None, ctx: DistributedContext,
                      max_grad_norm: float = 0.0) -> StepResult:
    """Forward and backward over ``micro_batches`` (gradients averaged), then one optimiser update.

    Args:
        model: the network, possibly wrapped in DistributedDataParallel.
        optimizer: its optimiser (learning rate already set for this step).
        micro_batches: this process's batches, on the model's device.
        loss_config: loss weights.
        distance_on: include the distance term.
        precision: autocast setting; ``scaler`` is its GradScaler (fp16) or None.
        ctx: the process group (skips are agreed across ranks).
        max_grad_norm: clip the total gradient norm to this (0 = no clipping).
    """
    core = model.module if hasattr(model, "module") else model
    saved_buffers = [b.detach().clone() for b in core.buffers()]
    optimizer.zero_grad(set_to_none=True)
    count = len(micro_batches)
    losses: list[float] = []
    depth_sum: list[float] | None = None
    distance_sum: list[float] | None = None

    def skip(reason: str) -> StepResult:
        optimizer.zero_grad(set_to_none=True)
        with torch.no_grad():
            for buffer, saved in zip(core.buffers(), saved_buffers):
                buffer.copy_(saved)
        return StepResult(loss=math.nan if not losses else sum(losses) / len(losses), depth=[], distance=None,
                          grad_norm=math.nan, skipped=True, reason=reason)

    for m, batch in enumerate(micro_batches):
        last = m == count - 1
        sync = contextlib.nullcontext() if last or not hasattr(model, "no_sync") else model.no_sync()
        with sync:
            with precision.autocast():
                output = _call(model, batch)
            breakdown = mvs_loss(output, batch, loss_config, distance_on)
            total = breakdown.total.float()
            if not distance_on:
                # Keep the distance head in the graph with a zero gradient: DDP expects a gradient for every
                # parameter on every step.
                volumes = [s.distance_volume for s in output.stages if s.distance_volume is not None]
                if volumes:
                    total = total + 0.0 * sum(v.float().mean() for v in volumes)
            finite = bool(torch.isfinite(total).item())
            if not all_true(finite, ctx):
                return skip("non-finite loss" if not finite else "non-finite loss on another rank")
            losses.append(float(total.item()))
            depth = [float(d.item()) for d in breakdown.depth]
            depth_sum = depth if depth_sum is None else [a + b for a, b in zip(depth_sum, depth)]
            if breakdown.distance is not None:
                dist_terms = [float(d.item()) for d in breakdown.distance]
                distance_sum = dist_terms if distance_sum is None else [a + b for a, b in
                                                                          zip(distance_sum, dist_terms)]
            scaled = total / count
            (scaler.scale(scaled) if scaler is not None else scaled).backward()

    if scaler is not None:
        scaler.unscale_(optimizer)
    params = [p for p in core.parameters() if p.grad is not None]
    limit = max_grad_norm if max_grad_norm > 0 else float("inf")
    grad_norm = float(torch.nn.utils.clip_grad_norm_(params, limit).item()) if params else 0.0
    if scaler is not None:
        scaler.step(optimizer)  # skips the update itself on inf/nan gradients and lowers the scale
        scaler.update()
        if not math.isfinite(grad_norm):
            return StepResult(loss=sum(losses) / count, depth=[], distance=None, grad_norm=grad_norm,
                              skipped=True, reason="non-finite gradient (fp16 scale lowered)")
    else:
        if not all_true(math.isfinite(grad_norm), ctx):
            return skip("non-finite gradient")
        optimizer.step()
    return StepResult(loss=sum(losses) / count, depth=[d / count for d in depth_sum or []],
                      distance=None if distance_sum is None else [d / count for d in distance_sum],
                      grad_norm=grad_norm)
