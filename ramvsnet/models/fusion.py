"""θ-fusion of the probability and distance volumes (the paper's Algorithm 1; docs/THETA.md).

depth = Σᵢ wᵢ dᵢ with wᵢ = Pᵢ·[|Sᵢ| ≤ θ] / Σⱼ Pⱼ·[|Sⱼ| ≤ θ]: the probabilities of the kept planes, renormalised
(equivalently a softmax of the logits over the kept planes only). The *kept mass* Σⱼ Pⱼ·[|Sⱼ| ≤ θ] says how much of
the probability the kept planes hold. Where it is at most ε (``min_kept_mass``; ε = 0: no plane is kept, or the kept
planes' probabilities underflow to exactly 0), the ``fallback`` decides:

* ``"all"``: use all planes (the plain expectation), so the result is always a convex combination of the
  hypotheses;
* ``"drop"``: the paper's Algorithm 1 read literally (D = 0, then only kept planes add to it): all weights are 0,
  the depth is 0 (no depth) and the pixel is reported as dropped.

With ε > 0 and ``"all"`` this is the guarded rule: a pixel whose kept planes hold almost none of P no longer jumps
to an improbable plane.

This module is the one implementation of the rule: the network, re-fusion from cached volumes, the recorder and
the viewer all call :func:`fuse_planes` (numpy callers through :func:`fuse_planes_numpy`).

The plain expectation (:func:`expected_depth`) goes through the same arithmetic with every plane kept, so θ = 1
(which keeps every plane, since |tanh| ≤ 1 also in floating point) reproduces it bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import Tensor

Fallback = Literal["all", "drop"]


@dataclass
class FusedPlanes:
    """θ-fusion of one stage.

    Attributes:
        weights: (B, D, H, W) non-negative per-plane weights, summing to 1 over D, or all 0 at dropped pixels.
        kept_mass: (B, H, W) Σ of the probabilities of the kept planes, in [0, 1].
        dropped: (B, H, W) bool, True where the fallback is ``"drop"`` and the kept mass is ≤ ε.
    """

    weights: Tensor
    kept_mass: Tensor
    dropped: Tensor


def _check(prob: Tensor, *others: Tensor) -> None:
    if prob.dim() != 4:
        raise ValueError(f"prob must be (B, D, H, W), got {tuple(prob.shape)}")
    for t in others:
        if t.shape != prob.shape:
            raise ValueError(f"volumes must share prob's shape {tuple(prob.shape)}, got {tuple(t.shape)}")


def _normalise(weights: Tensor) -> Tensor:
    return weights / weights.sum(dim=1, keepdim=True)


def fuse_planes(prob: Tensor, distance: Tensor, theta: float, fallback: Fallback = "all",
                min_kept_mass: float = 0.0) -> FusedPlanes:
    """θ-fusion weights, kept mass and dropped pixels (see the module docstring).

    Args:
        prob: (B, D, H, W) softmax probabilities over the D hypotheses.
        distance: (B, D, H, W) predicted signed distance (tanh range).
        theta: keep planes with |distance| ≤ theta; (0, 1].
        fallback: ``"all"`` or ``"drop"``, where the kept mass is ≤ ``min_kept_mass``.
        min_kept_mass: ε in [0, 1).
    """
    _check(prob, distance)
    if fallback not in ("all", "drop"):
        raise ValueError(f"fallback must be 'all' or 'drop', got {fallback!r}")
    # prob · [|S| ≤ θ] as a product with a 0/1 mask of prob's dtype: the same values as torch.where (p · 1 = p,
    # p · 0 = 0 for the finite, non-negative probabilities) and gradient, but a vectorised kernel: torch.where on
    # a (B, D, H, W) condition is a scalar loop on CPU and took most of re-fusion's time.
    kept = prob * (distance.abs() <= theta).to(prob.dtype)
    kept_mass = kept.sum(dim=1, keepdim=True)
    passes = kept_mass > min_kept_mass
    if fallback == "all":
        weights = _normalise(torch.where(passes, kept, prob))
        dropped = torch.zeros_like(passes[:, 0])
    else:
        weights = torch.where(passes, kept / torch.where(passes, kept_mass, 1.0), 0.0)
        dropped = ~passes[:, 0]
    return FusedPlanes(weights=weights, kept_mass=kept_mass[:, 0].clamp(0.0, 1.0), dropped=dropped)


@dataclass(frozen=True)
class FusionRule:
    """θ-fusion as a run applies it, stage by stage (``ModelConfig`` fields; the network's own rule).

    Attributes:
        theta: the threshold on |S|.
        stages: ``"all"`` or ``"last"``: which stages fuse (the others use the plain expectation).
        fallback: ``"all"`` or ``"drop"``, used at the last stage only (earlier stages fall back to all planes).
        min_kept_mass: ε of the guard.
    """

    theta: float
    stages: str = "all"
    fallback: Fallback = "all"
    min_kept_mass: float = 0.0

    @classmethod
    def from_config(cls, config: object, theta: float) -> FusionRule:
        """The rule of a ``ModelConfig`` or of its dict (as run.json stores it); absent fields take defaults."""
        get = config.get if isinstance(config, dict) else (lambda k, d: getattr(config, k, d))
        return cls(theta=float(theta), stages=str(get("fusion_stages", "all")),
                   fallback=str(get("fusion_fallback", "all")),  # type: ignore[arg-type]
                   min_kept_mass=float(get("fusion_min_kept_mass", 0.0)))

    def fuses(self, stage_index: int, num_stages: int) -> bool:
        """Whether 0-based stage ``stage_index`` of ``num_stages`` θ-fuses."""
        return self.stages == "all" or stage_index == num_stages - 1

    def fallback_at(self, stage_index: int, num_stages: int) -> Fallback:
        return self.fallback if stage_index == num_stages - 1 else "all"

    def fuse(self, prob: Tensor, distance: Tensor, stage_index: int, num_stages: int) -> FusedPlanes:
        """:func:`fuse_planes` for that stage (a stage that does not fuse keeps every plane, kept mass 1)."""
        if not self.fuses(stage_index, num_stages):
            return FusedPlanes(weights=_normalise(prob), kept_mass=torch.ones_like(prob[:, 0]),
                               dropped=torch.zeros_like(prob[:, 0], dtype=torch.bool))
        return fuse_planes(prob, distance, self.theta, self.fallback_at(stage_index, num_stages),
                           self.min_kept_mass)


def fuse_planes_numpy(prob: np.ndarray, distance: np.ndarray, hypotheses: np.ndarray, theta: float,
                      fallback: Fallback = "all", min_kept_mass: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fuse_planes` for one view's cached (D, H, W) volumes (any float dtype), in float32.

    Returns:
        depth (H, W) float32 scene units (0 where dropped), kept mass (H, W) float32, dropped (H, W) bool.
    """
    as_tensor = [torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))[None]
                 for a in (prob, distance, hypotheses)]
    fused = fuse_planes(as_tensor[0], as_tensor[1], theta, fallback, min_kept_mass)
    depth = weighted_depth(fused.weights, as_tensor[2])
    return depth[0].numpy(), fused.kept_mass[0].numpy(), fused.dropped[0].numpy()


def fusion_weights(prob: Tensor, distance: Tensor, theta: float, fallback: Fallback = "all",
                   min_kept_mass: float = 0.0) -> Tensor:
    """Per-plane weights of θ-fusion: :attr:`FusedPlanes.weights` of :func:`fuse_planes`.

    Args:
        prob: (B, D, H, W) softmax probabilities over the D hypotheses.
        distance: (B, D, H, W) predicted signed distance (tanh range).
        theta: keep planes with |distance| ≤ theta; (0, 1].
        fallback, min_kept_mass: see :func:`fuse_planes` (defaults: today's rule, all planes where none is kept).

    Returns:
        (B, D, H, W) non-negative weights summing to 1 over D (0 at dropped pixels): prob on the kept planes,
        renormalised; with ``"all"``, prob itself (renormalised) where the kept mass is ≤ ε.
    """
    return fuse_planes(prob, distance, theta, fallback, min_kept_mass).weights


def weighted_depth(weights: Tensor, hypotheses: Tensor) -> Tensor:
    """Σ_D weights · hypotheses: (B, D, H, W) × (B, D, H, W) → (B, H, W)."""
    _check(weights, hypotheses)
    return (weights * hypotheses).sum(dim=1)


def theta_fusion(prob: Tensor, distance: Tensor, hypotheses: Tensor, theta: float, fallback: Fallback = "all",
                 min_kept_mass: float = 0.0) -> Tensor:
    """Depth from the planes whose signed distance passes the threshold (see the module docstring).

    Args:
        prob: (B, D, H, W) softmax probabilities over hypotheses.
        distance: (B, D, H, W) predicted signed distance in (−1, 1).
        hypotheses: (B, D, H, W) hypothesis depths, scene units.
        theta: threshold in (0, 1] (paper: 0.1).
        fallback, min_kept_mass: see :func:`fuse_planes`.

    Returns:
        (B, H, W) depth, scene units, within [min_D hypotheses, max_D hypotheses] per pixel (0 where dropped).
    """
    if not 0.0 < theta <= 1.0:
        raise ValueError(f"theta must lie in (0, 1], got {theta}")
    _check(prob, distance, hypotheses)
    return weighted_depth(fusion_weights(prob, distance, theta, fallback, min_kept_mass), hypotheses)


def expected_depth(prob: Tensor, hypotheses: Tensor) -> Tensor:
    """Plain probability-weighted depth over all planes: (B, D, H, W) × (B, D, H, W) → (B, H, W), scene units."""
    _check(prob, hypotheses)
    return weighted_depth(_normalise(prob), hypotheses)
