"""The learning-rate and loss schedule as pure functions of the optimiser step.

The rate is recomputed from the step before every optimiser step (no scheduler object with hidden state), so
resuming needs only the step: ``lr(step) = lr · warm-up(step) · gamma^(#milestones ≤ epoch(step))`` with
``epoch(step) = step // steps_per_epoch`` and a linear warm-up from ``warmup_start_factor`` to 1 over
``warmup_steps`` steps (CasMVSNet's warm-up multi-step rule).
"""

from __future__ import annotations

import bisect

import torch

from ramvsnet.training.config import TrainConfig

__all__ = ["distance_enabled", "epoch_of_step", "learning_rate", "set_learning_rate"]


def epoch_of_step(step: int, steps_per_epoch: int) -> int:
    """The 0-based epoch that optimiser step ``step`` (0-based) belongs to."""
    return step // max(1, steps_per_epoch)


def learning_rate(config: TrainConfig, step: int, steps_per_epoch: int) -> float:
    """The rate used by optimiser step ``step`` (0-based).

    Args:
        config: ``lr``, ``lr_milestones`` (epochs), ``lr_gamma``, ``warmup_steps``, ``warmup_start_factor``.
        step: the optimiser step about to be taken.
        steps_per_epoch: optimiser steps in one epoch.
    """
    epoch = epoch_of_step(step, steps_per_epoch)
    decay = config.lr_gamma ** bisect.bisect_right(config.lr_milestones, epoch)
    if config.warmup_steps > 0 and step < config.warmup_steps:
        start = config.warmup_start_factor
        warm = start + (1.0 - start) * step / config.warmup_steps
    else:
        warm = 1.0
    return config.lr * warm * decay


def distance_enabled(config: TrainConfig, epoch: int) -> bool:
    """True when the distance term is in the loss during ``epoch`` (0-based)."""
    return epoch >= config.distance_start_epoch


def set_learning_rate(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Sets ``lr`` on every parameter group."""
    for group in optimizer.param_groups:
        group["lr"] = lr
