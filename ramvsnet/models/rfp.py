"""Recursive Feature Pyramid (DetectoRS, Qiao et al. 2021) around the CasMVSNet FPN.

Pass 1 is the plain FPN (bottom-up encoder + top-down path). Pass 2 runs a second bottom-up encoder (its own
weights) that receives pass 1's top-down maps as feedback: a 1×1 conv per level (32 internal channels → the level's
channels) whose output is added after the level's first block. The same top-down path (shared weights, as the
DetectoRS neck) then produces pass-2 outputs, and each output level is fused with pass 1's by a learned pixel-wise
gate ``g = sigmoid(conv1×1(out₂))``: ``out = g·out₂ + (1 − g)·out₁``. Output shapes equal the plain FPN's.

DetectoRS uses ASPP in its feedback connections; at 8–32 channels a 1×1 conv is the light equivalent (our choice;
the paper does not describe its RFP).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ramvsnet.models.fpn import BottomUpEncoder, TopDown


class RecursiveFeaturePyramid(nn.Module):
    """Two-pass recursive FPN: one image → features at 1/4, 1/2 and 1 of its resolution.

    Args:
        feature_channels: output channels coarse to fine (paper: 32, 16, 8).
    """

    def __init__(self, feature_channels: tuple[int, int, int] = (32, 16, 8)) -> None:
        super().__init__()
        self.encoder = BottomUpEncoder()
        self.encoder_pass2 = BottomUpEncoder()
        self.top_down = TopDown(feature_channels)
        inner = TopDown.inner_channels
        self.feedback = nn.ModuleList([nn.Conv2d(inner, c, 1) for c in BottomUpEncoder.channels])
        self.gates = nn.ModuleList([nn.Conv2d(c, 1, 1) for c in feature_channels])

    def forward(self, image: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Args: image (B, 3, H, W) normalised. Returns ((B, C1, H/4, W/4), (B, C2, H/2, W/2), (B, C3, H, W))."""
        outputs1, inner = self.top_down(*self.encoder(image))  # inner: full, half, quarter
        feedback = (self.feedback[0](inner[0]), self.feedback[1](inner[1]), self.feedback[2](inner[2]))
        del inner
        outputs2, _ = self.top_down(*self.encoder_pass2(image, feedback))
        fused = []
        for gate, out1, out2 in zip(self.gates, outputs1, outputs2):
            g = torch.sigmoid(gate(out2))
            fused.append(out1 + g * (out2 - out1))
        return fused[0], fused[1], fused[2]
