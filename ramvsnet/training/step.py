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

__all__ = ["StepResult", "TermProbe", "optimisation_step", "probe_terms"]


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
        terms: the loss-term probe of this step, or None when not probed.
    """

    loss: float
    depth: list[float]
    distance: list[float] | None
    grad_norm: float
    skipped: bool = False
    reason: str = ""
    terms: TermProbe | None = None


@dataclass
class TermProbe:
    """How the two loss terms compare on one micro-batch.

    Attributes:
        distance_share: λ-weighted distance term / total loss, in [0, 1].
        trunk_grad_depth: norm of the depth term's gradient on the 3D U-Net trunks' parameters.
        trunk_grad_distance: norm of the λ-weighted distance term's gradient there (the shared weights both
            branches train; with ``distance_network = "separate"`` the distance reaches them only through the
            cost volume's features).
    """

    distance_share: float
    trunk_grad_depth: float
    trunk_grad_distance: float


def _grad_norm(term: torch.Tensor, params: list[nn.Parameter]) -> float:
    if not params or not term.requires_grad:  # a frozen trunk (TrainConfig.trainable)
        return 0.0
    grads = torch.autograd.grad(term, params, retain_graph=True, allow_unused=True)
    squares = [g.float().pow(2).sum() for g in grads if g is not None]
    return float(torch.stack(squares).sum().sqrt().item()) if squares else 0.0


def probe_terms(core: nn.Module, depth_total: torch.Tensor, distance_total: torch.Tensor) -> TermProbe:
    """Each term's share of the loss and its gradient norm on ``core.regularizations`` (graph kept)."""
    params = [p for p in core.regularizations.parameters() if p.requires_grad]
    total = float((depth_total + distance_total).item())
    share = float(distance_total.item()) / total if total > 0 else 0.0
    return TermProbe(distance_share=share, trunk_grad_depth=_grad_norm(depth_total, params),
                     trunk_grad_distance=_grad_norm(distance_total, params))


def _call(model: nn.Module, batch: MVSBatch):
    return model(batch.images, batch.intrinsics, batch.extrinsics, batch.depth_min, batch.depth_max)


def optimisation_step(model: nn.Module, optimizer: torch.optim.Optimizer, micro_batches: list[MVSBatch],
                      loss_config: LossConfig, distance_on: bool, precision: Precision,
                      scaler: torch.amp.GradScaler | None, ctx: DistributedContext,
                      max_grad_norm: float = 0.0, probe: bool = False) -> StepResult:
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
        probe: measure the loss terms on the first micro-batch (:class:`TermProbe`).
    """
    core = model.module if hasattr(model, "module") else model
    saved_buffers = [b.detach().clone() for b in core.buffers()]
    optimizer.zero_grad(set_to_none=True)
    count = len(micro_batches)
    losses: list[float] = []
    depth_sum: list[float] | None = None
    distance_sum: list[float] | None = None
    terms: TermProbe | None = None
    tau = float(getattr(getattr(core, "config", None), "sdf_scale_planes", 10.0))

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
            breakdown = mvs_loss(output, batch, loss_config, distance_on, tau)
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
            if probe and m == 0 and breakdown.distance_total is not None:
                terms = probe_terms(core, breakdown.depth_total, breakdown.distance_total)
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
                      grad_norm=grad_norm, terms=terms)
