"""θ-fusion of the probability and distance volumes (the paper's Algorithm 1; CONTRACTS.md, run folder).

depth = Σᵢ wᵢ dᵢ with wᵢ = Pᵢ·[|Sᵢ| ≤ θ] / Σⱼ Pⱼ·[|Sⱼ| ≤ θ]: the probabilities of the kept planes, renormalised
(equivalently a softmax of the logits over the kept planes only). Where no plane is kept, all planes are used.
Where planes are kept but their probabilities sum to exactly 0 (float underflow of far planes), all planes are used
as well, so the result is always a convex combination of the hypotheses.

The plain expectation (:func:`expected_depth`) goes through the same arithmetic with every plane kept, so θ = 1
(which keeps every plane, since |tanh| ≤ 1 also in floating point) reproduces it bit for bit.
"""

from __future__ import annotations

import torch
from torch import Tensor


def _check(prob: Tensor, *others: Tensor) -> None:
    if prob.dim() != 4:
        raise ValueError(f"prob must be (B, D, H, W), got {tuple(prob.shape)}")
    for t in others:
        if t.shape != prob.shape:
            raise ValueError(f"volumes must share prob's shape {tuple(prob.shape)}, got {tuple(t.shape)}")


def _normalise(weights: Tensor) -> Tensor:
    return weights / weights.sum(dim=1, keepdim=True)


def fusion_weights(prob: Tensor, distance: Tensor, theta: float) -> Tensor:
    """Per-plane weights of θ-fusion.

    Args:
        prob: (B, D, H, W) softmax probabilities over the D hypotheses.
        distance: (B, D, H, W) predicted signed distance (tanh range).
        theta: keep planes with |distance| ≤ theta; (0, 1].

    Returns:
        (B, D, H, W) non-negative weights summing to 1 over D: prob on the kept planes, renormalised; prob itself
        (renormalised) where no plane is kept or the kept planes have zero total probability.
    """
    _check(prob, distance)
    kept = torch.where(distance.abs() <= theta, prob, torch.zeros_like(prob))
    kept_mass = kept.sum(dim=1, keepdim=True)
    chosen = torch.where(kept_mass > 0, kept, prob)
    return _normalise(chosen)


def weighted_depth(weights: Tensor, hypotheses: Tensor) -> Tensor:
    """Σ_D weights · hypotheses: (B, D, H, W) × (B, D, H, W) → (B, H, W)."""
    _check(weights, hypotheses)
    return (weights * hypotheses).sum(dim=1)


def theta_fusion(prob: Tensor, distance: Tensor, hypotheses: Tensor, theta: float) -> Tensor:
    """Depth from the planes whose signed distance passes the threshold (see the module docstring).

    Args:
        prob: (B, D, H, W) softmax probabilities over hypotheses.
        distance: (B, D, H, W) predicted signed distance in (−1, 1).
        hypotheses: (B, D, H, W) hypothesis depths, scene units.
        theta: threshold in (0, 1] (paper: 0.1).

    Returns:
        (B, H, W) depth, scene units, within [min_D hypotheses, max_D hypotheses] per pixel.
    """
    if not 0.0 < theta <= 1.0:
        raise ValueError(f"theta must lie in (0, 1], got {theta}")
    _check(prob, distance, hypotheses)
    return weighted_depth(fusion_weights(prob, distance, theta), hypotheses)


def expected_depth(prob: Tensor, hypotheses: Tensor) -> Tensor:
    """Plain probability-weighted depth over all planes: (B, D, H, W) × (B, D, H, W) → (B, H, W), scene units."""
    _check(prob, hypotheses)
    return weighted_depth(_normalise(prob), hypotheses)
