"""The training loss: L = Σ_s w_s · (L1(depth_s) + λ · L1(S_s)) over valid GT (PAPER.md, "Loss").

Per stage s the depth term is the mean absolute error between the stage's depth and its GT over valid
pixels; the distance term is the mean absolute error between the predicted distance volume S (tanh range)
and the target ``tanh(sided_distance / τ_s)`` over valid (pixel, plane) pairs, with
``τ_s = sdf_scale_planes × stage interval``. Targets are computed without gradients from the detached
hypotheses of the stage and the reference view's full-resolution GT.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ramvsnet.data.batch import MVSBatch
from ramvsnet.models.outputs import MVSOutput, StageOutput
from ramvsnet.supervision.sided_distance import distance_to_target, sided_distance_patch
from ramvsnet.supervision.targets import StageTarget, stage_target

__all__ = ["LossBreakdown", "LossConfig", "distance_target", "masked_l1", "mvs_loss"]


@dataclass
class LossConfig:
    """Loss weights and the distance target's parameters.

    Attributes:
        stage_weights: w_s per stage, coarse to fine (the paper: an unweighted sum; CasMVSNet used 0.5, 1, 2).
        distance_weight: λ on the distance term (the paper: 0.1).
        patch_size: k of the sided-distance patch search (the paper: 5).
        sdf_scale_planes: τ_s in hypothesis spacings of the stage; θ = 0.1 ≈ one spacing at 10.
    """

    stage_weights: tuple[float, ...] = (1.0, 1.0, 1.0)
    distance_weight: float = 0.1
    patch_size: int = 5
    sdf_scale_planes: float = 10.0


@dataclass
class LossBreakdown:
    """The total loss and its unweighted per-stage terms, coarse to fine.

    Attributes:
        total: scalar Σ_s w_s · (depth_s + λ · distance_s), differentiable.
        depth: per-stage mean L1 depth error over valid pixels, scene units.
        distance: per-stage mean L1 distance-volume error over valid (pixel, plane) pairs, or None when
            the distance term is off or the model has no distance branch.
    """

    total: Tensor
    depth: tuple[Tensor, ...]
    distance: tuple[Tensor, ...] | None


def masked_l1(prediction: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean |prediction − target| over ``mask``; 0 (still attached to the graph, zero gradient) when empty.

    Masked-out entries never reach the gradient, even where ``target`` is NaN or inf.
    """
    target = torch.where(mask, target, prediction.detach())
    error = torch.where(mask, (prediction - target).abs(), torch.zeros_like(prediction))
    return error.sum() / mask.sum().clamp_min(1).to(prediction.dtype)


@torch.no_grad()
def distance_target(stage: StageOutput, target: StageTarget, config: LossConfig) -> tuple[Tensor, Tensor]:
    """The tanh-range distance target of one stage and where it is valid.

    Args:
        stage: the stage's output; ``hypotheses`` (B, D, H_s, W_s) and ``interval`` (B,) are used.
        target: the stage's GT (:func:`ramvsnet.supervision.targets.stage_target`).
        config: patch size and ``sdf_scale_planes``.

    Returns:
        target (B, D, H_s, W_s) in (−1, 1) and valid (B, D, H_s, W_s) bool.
    """
    hypotheses = stage.hypotheses.detach()
    sided = sided_distance_patch(target.depth, target.mask, target.intrinsics, hypotheses, config.patch_size)
    scale = config.sdf_scale_planes * stage.interval.detach().to(hypotheses.dtype).reshape(-1)
    scale = scale.expand(hypotheses.shape[0]) if scale.numel() == 1 else scale
    return distance_to_target(sided.distance, scale), sided.valid


def mvs_loss(output: MVSOutput, batch: MVSBatch, config: LossConfig, distance_enabled: bool) -> LossBreakdown:
    """The training loss of one batch.

    Args:
        output: the cascade's stages, coarse to fine; ``depth`` (B, H_s, W_s) and, for the distance term,
            ``distance_volume``, ``hypotheses`` (B, D, H_s, W_s) and ``interval`` (B,).
        batch: ``depth_gt`` (B, H, W), ``mask`` (B, H, W) and ``intrinsics[:, 0]`` (reference view, full
            resolution) are used.
        config: weights and distance-target parameters.
        distance_enabled: add the distance term (the paper switches it on at epoch 10). Ignored, with
            ``distance`` None, when the model has no distance branch.

    Returns:
        :class:`LossBreakdown`.

    Raises:
        InputError: when the batch has no GT depth.
        ValueError: when ``stage_weights`` does not match the number of stages, or only some stages have a
            distance volume.
    """
    stages = output.stages
    if len(config.stage_weights) != len(stages):
        raise ValueError(f"{len(config.stage_weights)} stage weights for {len(stages)} stages")
    has_branch = [stage.distance_volume is not None for stage in stages]
    if any(has_branch) and not all(has_branch):
        raise ValueError("only some stages have a distance volume")
    use_distance = distance_enabled and all(has_branch)

    depth_terms: list[Tensor] = []
    distance_terms: list[Tensor] = []
    total = stages[0].depth.new_zeros(())
    for weight, stage in zip(config.stage_weights, stages):  # stages differ in shape
        size = (int(stage.depth.shape[-2]), int(stage.depth.shape[-1]))
        target = stage_target(batch.depth_gt, batch.mask, batch.intrinsics[:, 0], size)
        depth_term = masked_l1(stage.depth, target.depth.to(stage.depth.dtype), target.mask)
        depth_terms.append(depth_term)
        stage_total = depth_term
        if use_distance:
            sdf_target, sdf_valid = distance_target(stage, target, config)
            distance_term = masked_l1(stage.distance_volume, sdf_target.to(stage.distance_volume.dtype),
                                      sdf_valid)
            distance_terms.append(distance_term)
            stage_total = stage_total + config.distance_weight * distance_term
        total = total + weight * stage_total
    return LossBreakdown(total, tuple(depth_terms), tuple(distance_terms) if use_distance else None)
