"""The two heads on the shared U-Net trunk: probability (softmax over depth) and signed distance (tanh).

The paper describes P = softmax(3D-CNN(C)) and S = tanh(3D-CNN(C)). By default both 3D CNNs share the U-Net trunk
(``regularization.py``) and each head is one 3×3×3 conv on the trunk feature (the probability head is CasMVSNet's).
With ``ModelConfig.distance_network = "separate"``, S comes from :class:`DistanceNetwork`, a light 3D CNN of its own
on the cost volume C (the paper's "tanh-based 3D CNN"), so the distance supervision trains weights that only it uses
besides shaping the shared cost. Softmax and tanh run in float32 even under bf16 autocast.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ramvsnet.models import native_conv


def _head_conv(conv: nn.Conv3d, trunk: Tensor) -> Tensor:
    """A head's 3×3×3 conv: the module's call with autograd or hooks, else the same conv through
    :func:`~ramvsnet.models.native_conv.conv3d` (torch's dispatcher would run its slow path on small stages)."""
    if torch.is_grad_enabled() or conv._forward_hooks or conv._forward_pre_hooks:
        return conv(trunk)
    return native_conv.conv3d(trunk, conv.weight, conv.bias, conv.stride, conv.padding)


class ProbabilityHead(nn.Module):
    """Trunk (B, b, D, H, W) → probability volume (B, D, H, W), softmax over D (sums to 1 per pixel)."""

    def __init__(self, trunk_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv3d(trunk_channels, 1, 3, padding=1, bias=False)

    def forward(self, trunk: Tensor) -> Tensor:
        logits = _head_conv(self.conv, trunk).squeeze(1).to(torch.float32)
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
        out = _head_conv(self.conv, trunk).squeeze(1).to(torch.float32)
        return torch.tanh(out)


def probability_and_distance(prob_head: ProbabilityHead, distance_head: DistanceHead,
                             trunk: Tensor) -> tuple[Tensor, Tensor]:
    """Both heads on one trunk (B, b, D, H, W) → (P, S), each (B, D, H, W) float32.

    Without autograd the two 3×3×3 convs run as one conv with two output channels: a conv with one output channel
    costs oneDNN about as much as one with two (it is bound by reading the trunk), so this halves the heads' time.
    With autograd, or where either head has forward hooks (which must see their module's call), the heads run one
    after the other, as modules.
    """
    hooked = any(m._forward_hooks or m._forward_pre_hooks for m in (prob_head, distance_head, prob_head.conv,
                                                                     distance_head.conv))
    if torch.is_grad_enabled() or hooked:
        return prob_head(trunk), distance_head(trunk)
    weight = torch.cat([prob_head.conv.weight, distance_head.conv.weight])
    bias = torch.cat([torch.zeros_like(distance_head.conv.bias), distance_head.conv.bias])
    both = native_conv.conv3d(trunk, weight, bias, 1, 1).to(torch.float32)
    return torch.softmax(both[:, 0], dim=1), torch.tanh(both[:, 1])


class DistanceNetwork(nn.Module):
    """Cost volume (B, C, D, H, W) → signed-distance volume (B, D, H, W) in (−1, 1): a light 3D CNN of its own.

    Three 3×3×3 convs (C → b → b → 1, conv-BN-ReLU between), then tanh: a receptive field of 7 planes × 7×7 pixels,
    enough to see the cost's minimum along the ray from every plane of a stage-3 window (8 planes). With b = 8 it
    costs about as much as the U-Net's first level.
    """

    def __init__(self, cost_channels: int, base_channels: int = 8) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            nn.Conv3d(cost_channels, base_channels, 3, padding=1, bias=False),
            nn.BatchNorm3d(base_channels),
            nn.ReLU(inplace=True),
            nn.Conv3d(base_channels, base_channels, 3, padding=1, bias=False),
            nn.BatchNorm3d(base_channels),
            nn.ReLU(inplace=True),
            nn.Conv3d(base_channels, 1, 3, padding=1),
        )

    def forward(self, cost: Tensor) -> Tensor:
        out = self.layers(cost).squeeze(1).to(torch.float32)
        return torch.tanh(out)
