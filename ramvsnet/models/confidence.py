"""CasMVSNet's photometric confidence: probability mass of the 4 planes around the expected plane index.

For a pixel with per-plane weights w (the ones its depth was computed with) the expected index is
k = Σᵢ i·wᵢ; the confidence is P_{j−1} + P_j + P_{j+1} + P_{j+2} with j = floor(k) (planes outside [0, D) count 0).
It lies in [0, 1] and is 1 when all probability sits within the window.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def expected_index(weights: Tensor) -> Tensor:
    """Args: weights (B, D, H, W) summing to 1 over D. Returns (B, H, W) float expected plane index in [0, D − 1]."""
    d = weights.shape[1]
    idx = torch.arange(d, device=weights.device, dtype=weights.dtype).view(1, d, 1, 1)
    return (weights * idx).sum(dim=1)


def photometric_confidence(prob: Tensor, index: Tensor | None = None) -> Tensor:
    """Sum of the probabilities of the 4 planes around the expected index.

    Args:
        prob: (B, D, H, W) softmax probabilities over hypotheses.
        index: (B, H, W) expected plane index (e.g. of the θ-fused weights); default: the expectation under prob.

    Returns:
        (B, H, W) confidence in [0, 1].
    """
    if prob.dim() != 4:
        raise ValueError(f"prob must be (B, D, H, W), got {tuple(prob.shape)}")
    d = prob.shape[1]
    if index is None:
        index = expected_index(prob)
    # window_sum[j] = P[j-1] + P[j] + P[j+1] + P[j+2]: pad D by 1 before and 2 after, sum 4 consecutive planes.
    padded = F.pad(prob, (0, 0, 0, 0, 1, 2))
    window_sum = padded[:, 0:d] + padded[:, 1:d + 1] + padded[:, 2:d + 2] + padded[:, 3:d + 3]
    j = index.detach().floor().long().clamp(0, d - 1).unsqueeze(1)
    return window_sum.gather(1, j).squeeze(1).clamp(0.0, 1.0)
