"""The training loss: L = Σ_s w_s · (L1(depth_s) + λ · L1(S_s)) over valid GT (the paper's loss).

Per stage s the depth term is the mean absolute error between the stage's depth and its GT over valid
pixels; the distance term is the mean absolute error between the predicted distance volume S (tanh range)
and the target ``tanh(sided_distance / τ_s)`` over valid (pixel, plane) pairs, with
``τ_s = ModelConfig.sdf_scale_planes × stage interval``. Targets are computed without gradients from the detached
hypotheses of the stage and the reference view's full-resolution GT.

Units of the balance (``LossConfig.distance_units``). The depth term is in scene units (mm on DTU); S is in tanh
units. Added as they are (``"tanh"``, the paper's formula read literally), an S error of one plane spacing
(≈ 0.1 at τ = 10 spacings) weighs like a depth error of 0.1 mm × λ, so with λ = 0.1 the distance term was 0.2 %
of the loss of the shipped weights and barely trained anything. With ``"scene"`` (the default) the S error is
converted to scene units first, ``τ_s × |S − S*|`` (the distance it stands for near the surface, where
tanh(x) ≈ x), so both terms are millimetres and λ says directly how much one millimetre of distance error is worth
against one of depth error.

Weighting across depths (``LossConfig.depth_weighting``). The paper's L1 in scene units (``"none"``, the default)
suits DTU, where every item lies 425–935 mm away. Mixed training data does not: an item whose GT reaches a wall
4 m away, or a capture in other units, outweighs a table-top item by its scale alone. ``"inverse_depth"`` multiplies
every pixel's depth error, and the distance errors of its planes, by ``reference_depth / d*`` (d* its GT depth):
the relative error, the quantity AbsRel scores, expressed in scene units at ``reference_depth`` (700 mm, the middle
of DTU's range), so the loss still reads in millimetres on DTU-like items and λ keeps its meaning. The per-stage
``LossBreakdown.depth`` stays the unweighted L1 in scene units either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from ramvsnet.data.batch import MVSBatch
from ramvsnet.errors import InputError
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
        distance_units: ``"scene"`` (the S error times τ_s, scene units, like the depth term) or ``"tanh"`` (S
            error as it is); see the module docstring. τ itself is ``ModelConfig.sdf_scale_planes``.
        depth_weighting: ``"none"`` (every valid pixel alike, the paper) or ``"inverse_depth"`` (each pixel's
            terms times ``reference_depth / d*``); see the module docstring.
        reference_depth: the depth, scene units, at which ``"inverse_depth"`` leaves an error as it is (> 0).
    """

    stage_weights: tuple[float, ...] = (1.0, 1.0, 1.0)
    distance_weight: float = 0.1
    patch_size: int = 5
    distance_units: Literal["scene", "tanh"] = "scene"
    depth_weighting: Literal["none", "inverse_depth"] = "none"
    reference_depth: float = 700.0

    def __post_init__(self) -> None:
        """InputError(``"LossConfig"``, field) for a value the loss cannot use (caught here, not at the first
        step that needs it): a patch size that is not a positive odd integer, stage weights or λ that are not
        finite numbers ≥ 0, or stage weights that are all 0 (nothing would be trained). The number of stage
        weights is checked against the model by :func:`ramvsnet.training.config.check_loss_fits_model`."""
        src = "LossConfig"
        patch = self.patch_size
        if isinstance(patch, bool) or not isinstance(patch, int) or patch < 1 or patch % 2 == 0:
            raise InputError(src, "patch_size", f"must be a positive odd integer (the paper: 5), got {patch!r}")
        weights = self.stage_weights
        if not isinstance(weights, (tuple, list)) or not all(_is_number(w) and w >= 0 for w in weights):
            raise InputError(src, "stage_weights", f"must be a list of finite numbers ≥ 0, got {weights!r}")
        if not any(w > 0 for w in weights):
            raise InputError(src, "stage_weights", f"needs at least one weight > 0, got {list(weights)!r}")
        self.stage_weights = tuple(float(w) for w in weights)
        if not _is_number(self.distance_weight) or self.distance_weight < 0:
            raise InputError(src, "distance_weight", f"must be a finite number ≥ 0, got {self.distance_weight!r}")


def _is_number(value: object) -> bool:
    """True for a finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass
class LossBreakdown:
    """The total loss and its unweighted per-stage terms, coarse to fine.

    Attributes:
        total: scalar Σ_s w_s · (depth_s + λ · distance_s), differentiable.
        depth: per-stage mean L1 depth error over valid pixels, scene units (unweighted, whatever
            ``depth_weighting`` says; detached when weighted).
        distance: per-stage mean L1 distance-volume error over valid (pixel, plane) pairs, tanh units, or None
            when the distance term is off or the model has no distance branch.
        distance_loss: per-stage distance term as it enters the loss (before λ and the stage weight), in
            ``distance_units``, or None.
        depth_total, distance_total: Σ_s w_s · depth_s and Σ_s w_s · λ · distance_loss_s (the two parts of
            ``total``, differentiable; ``distance_total`` is None without the term).
    """

    total: Tensor
    depth: tuple[Tensor, ...]
    distance: tuple[Tensor, ...] | None
    distance_loss: tuple[Tensor, ...] | None = None
    depth_total: Tensor | None = None
    distance_total: Tensor | None = None


def masked_l1(prediction: Tensor, target: Tensor, mask: Tensor, weight: Tensor | None = None) -> Tensor:
    """Mean |prediction − target| (times ``weight``) over ``mask``; 0 (attached, zero gradient) when empty.

    ``weight`` broadcasts against ``prediction`` (e.g. (B, 1, H, W) for a (B, D, H, W) volume); the mean is over
    the masked entries' count, so weights of 1 give the plain masked L1. Masked-out entries never reach the
    gradient, even where ``target`` or ``weight`` is NaN or inf.
    """
    target = torch.where(mask, target, prediction.detach())
    error = (prediction - target).abs()
    if weight is not None:
        error = error * torch.where(mask, weight.to(error.dtype), torch.zeros((), dtype=error.dtype))
    error = torch.where(mask, error, torch.zeros_like(prediction))
    return error.sum() / mask.sum().clamp_min(1).to(prediction.dtype)


def _pixel_weight(target: StageTarget, config: LossConfig) -> Tensor | None:
    """(B, H_s, W_s) ``reference_depth / d*`` where the GT is valid (1 elsewhere), or None for ``"none"``."""
    if config.depth_weighting == "none":
        return None
    depth = torch.where(target.mask, target.depth, torch.ones_like(target.depth))
    return torch.where(target.mask, float(config.reference_depth) / depth.clamp_min(1e-6), torch.ones_like(depth))


def _tau(stage: StageOutput, sdf_scale_planes: float) -> Tensor:
    """(B,) τ_s = sdf_scale_planes × the stage's plane spacing, scene units."""
    b = stage.hypotheses.shape[0]
    scale = sdf_scale_planes * stage.interval.detach().to(stage.hypotheses.dtype).reshape(-1)
    return scale.expand(b) if scale.numel() == 1 else scale


@torch.no_grad()
def distance_target(stage: StageOutput, target: StageTarget, config: LossConfig,
                    sdf_scale_planes: float = 10.0) -> tuple[Tensor, Tensor]:
    """The tanh-range distance target of one stage and where it is valid.

    Args:
        stage: the stage's output; ``hypotheses`` (B, D, H_s, W_s) and ``interval`` (B,) are used.
        target: the stage's GT (:func:`ramvsnet.supervision.targets.stage_target`).
        config: the patch size.
        sdf_scale_planes: τ in plane spacings (``ModelConfig.sdf_scale_planes``).

    Returns:
        target (B, D, H_s, W_s) in (−1, 1) and valid (B, D, H_s, W_s) bool.
    """
    hypotheses = stage.hypotheses.detach()
    sided = sided_distance_patch(target.depth, target.mask, target.intrinsics, hypotheses, config.patch_size)
    return distance_to_target(sided.distance, _tau(stage, sdf_scale_planes)), sided.valid


def mvs_loss(output: MVSOutput, batch: MVSBatch, config: LossConfig, distance_enabled: bool,
             sdf_scale_planes: float = 10.0) -> LossBreakdown:
    """The training loss of one batch.

    Args:
        output: the cascade's stages, coarse to fine; ``depth`` (B, H_s, W_s) and, for the distance term,
            ``distance_volume``, ``hypotheses`` (B, D, H_s, W_s) and ``interval`` (B,).
        batch: ``depth_gt`` (B, H, W), ``mask`` (B, H, W) and ``intrinsics[:, 0]`` (reference view, full
            resolution) are used.
        config: weights and distance-target parameters.
        distance_enabled: add the distance term (the paper switches it on at epoch 10). Ignored, with
            ``distance`` None, when the model has no distance branch.
        sdf_scale_planes: τ in plane spacings (``ModelConfig.sdf_scale_planes`` of the model trained).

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
    distance_losses: list[Tensor] = []
    depth_total = stages[0].depth.new_zeros(())
    distance_total = stages[0].depth.new_zeros(())
    for weight, stage in zip(config.stage_weights, stages):  # stages differ in shape
        size = (int(stage.depth.shape[-2]), int(stage.depth.shape[-1]))
        target = stage_target(batch.depth_gt, batch.mask, batch.intrinsics[:, 0], size)
        gt_depth = target.depth.to(stage.depth.dtype)
        pixel_weight = _pixel_weight(target, config)
        if pixel_weight is None:
            depth_term = masked_l1(stage.depth, gt_depth, target.mask)
            depth_terms.append(depth_term)
        else:  # the logged term stays the plain L1; only the weighted one enters the loss
            depth_terms.append(masked_l1(stage.depth.detach(), gt_depth, target.mask))
            depth_term = masked_l1(stage.depth, gt_depth, target.mask, pixel_weight)
        depth_total = depth_total + weight * depth_term
        if use_distance:
            sdf_target, sdf_valid = distance_target(stage, target, config, sdf_scale_planes)
            sdf_target = sdf_target.to(stage.distance_volume.dtype)
            if pixel_weight is None:
                distance_term = masked_l1(stage.distance_volume, sdf_target, sdf_valid)
                distance_terms.append(distance_term)
            else:
                distance_terms.append(masked_l1(stage.distance_volume.detach(), sdf_target, sdf_valid))
                distance_term = masked_l1(stage.distance_volume, sdf_target, sdf_valid, pixel_weight.unsqueeze(1))
            if config.distance_units == "scene":  # τ_s |S − S*|: mean over the batch of per-item τ
                distance_term = distance_term * _tau(stage, sdf_scale_planes).mean().to(distance_term.dtype)
            distance_losses.append(distance_term)
            distance_total = distance_total + weight * config.distance_weight * distance_term
    total = depth_total + distance_total
    return LossBreakdown(total, tuple(depth_terms), tuple(distance_terms) if use_distance else None,
                         tuple(distance_losses) if use_distance else None, depth_total,
                         distance_total if use_distance else None)
