"""The two heads on the shared U-Net trunk: probability (softmax over depth) and signed distance (tanh).

PAPER.md describes P = softmax(3D-CNN(C)) and S = tanh(3D-CNN(C)). Both 3D CNNs share the U-Net trunk here
(``regularization.py``); each head is one 3×3×3 conv on the trunk feature (the probability head is CasMVSNet's).
Softmax and tanh run in float32 even under bf16 autocast.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class ProbabilityHead(nn.Module):
    """Trunk (B, b, D, H, W) → probability volume (B, D, H, W), softmax over D (sums to 1 per pixel)."""

    def __init__(self, trunk_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv3d(trunk_channels, 1, 3, padding=1, bias=False)

    def forward(self, trunk: Tensor) -> Tensor:
        logits = self.conv(trunk).squeeze(1).to(torch.float32)
        return torch.softmax(logits, dim=1)


class DistanceHead(nn.Module):
    """Trunk (B, b, D, H, W) → signed-distance volume (B, D, H, W) in (−1, 1) (tanh).

    One 3×3×3 conv and tanh, the twin of the probability head: the trunk carries what both branches need, and a
    deeper head would cost more than the +25 % time budget of the distance branch allows at full resolution
    (an 8-channel conv-BN-ReLU layer there is as expensive as the U-Net's first level).
    Sign and scale follow docs/ARCHITECTURE.md: positive in front of the surface, target tanh(dist / τ_s).
    """

    def __init__(self, trunk_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv3d(trunk_channels, 1, 3, padding=1)

    def forward(self, trunk: Tensor) -> Tensor:
        out = self.conv(trunk).squeeze(1).to(torch.float32)
        return torch.tanh(out)
