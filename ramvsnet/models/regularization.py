"""CasMVSNet's 3D U-Net cost regularisation, returning the shared trunk feature.

Levels of b, 2b, 4b, 8b channels (b = 8: 8/16/32/64), three stride-2 3×3×3 conv levels down, three stride-2
transposed convs up with additive skips. The output is the trunk feature (B, b, D, H, W) at the input's resolution;
the probability and distance heads (``heads.py``) both read it, so the distance branch costs one small head rather
than a second U-Net (a separate U-Net would roughly double the regularisation time and memory).

Any D, H, W work: a transposed conv gives 2·ceil(n/2) ≥ n along each axis and is cropped to the skip's size.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ramvsnet.models.native_conv import conv3d_relu, conv_transpose3d_relu


def fold_batch_norm(weight: Tensor, bn: nn.modules.batchnorm._BatchNorm, out_dim: int = 0) -> tuple[Tensor, Tensor]:
    """Weight and bias of a bias-free conv followed by an eval-mode BatchNorm, as one conv.

    Args:
        weight: the conv weight; its output channels lie along ``out_dim`` (0 for convs, 1 for transposed convs).
        bn: the BatchNorm (running statistics are used).

    Returns:
        (weight · γ/σ, β − μ·γ/σ) with σ = sqrt(running_var + eps).
    """
    scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
    shape = [1] * weight.dim()
    shape[out_dim] = -1
    return weight * scale.view(shape), bn.bias - bn.running_mean * scale


def _inference(module: nn.Module) -> bool:
    """Eval mode without autograd: conv-BN-ReLU blocks run as one folded conv and an in-place ReLU."""
    return not module.training and not torch.is_grad_enabled()


class ConvBnReLU3d(nn.Sequential):
    """Conv3d 3×3×3 (no bias) → BatchNorm3d → ReLU (folded into one conv at inference, through oneDNN's fused
    conv + ReLU on float32 CPUs: ``native_conv.py``)."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__(
            nn.Conv3d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: Tensor) -> Tensor:
        if not _inference(self):
            return super().forward(x)
        conv = self[0]
        weight, bias = fold_batch_norm(conv.weight, self[1])
        return conv3d_relu(x, weight, bias, conv.stride, conv.padding)


class DeconvBnReLU3d(nn.Sequential):
    """ConvTranspose3d 3×3×3 stride 2 (no bias, output ×2) → BatchNorm3d → ReLU (folded at inference)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(
            nn.ConvTranspose3d(in_channels, out_channels, 3, stride=2, padding=1, output_padding=1, bias=False),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: Tensor) -> Tensor:
        if not _inference(self):
            return super().forward(x)
        conv = self[0]
        weight, bias = fold_batch_norm(conv.weight, self[1], out_dim=1)
        return conv_transpose3d_relu(x, weight, bias, conv.stride, conv.padding, conv.output_padding)


def _crop_to(x: Tensor, like: Tensor) -> Tensor:
    d, h, w = like.shape[-3:]
    if x.shape[-3:] == like.shape[-3:]:
        return x
    return x[..., :d, :h, :w]


class CostRegularization(nn.Module):
    """3D U-Net: cost volume (B, C_in, D, H, W) → trunk feature (B, b, D, H, W).

    Args:
        in_channels: channels of the cost volume (the stage's feature channels).
        base_channels: b (CasMVSNet: 8).
    """

    def __init__(self, in_channels: int, base_channels: int = 8) -> None:
        super().__init__()
        b = base_channels
        self.out_channels = b
        self.conv0 = ConvBnReLU3d(in_channels, b)
        self.down1 = nn.Sequential(ConvBnReLU3d(b, 2 * b, stride=2), ConvBnReLU3d(2 * b, 2 * b))
        self.down2 = nn.Sequential(ConvBnReLU3d(2 * b, 4 * b, stride=2), ConvBnReLU3d(4 * b, 4 * b))
        self.down3 = nn.Sequential(ConvBnReLU3d(4 * b, 8 * b, stride=2), ConvBnReLU3d(8 * b, 8 * b))
        self.up2 = DeconvBnReLU3d(8 * b, 4 * b)
        self.up1 = DeconvBnReLU3d(4 * b, 2 * b)
        self.up0 = DeconvBnReLU3d(2 * b, b)

    def forward(self, cost: Tensor) -> Tensor:
        """Args: cost (B, C_in, D, H, W). Returns the trunk feature (B, b, D, H, W)."""
        return self._from_first_level(self.conv0(cost))

    def consume(self, costs: list[Tensor]) -> Tensor:
        """:meth:`forward` on the one cost in ``costs``, which it pops: the cost is freed once the first conv has
        read it, not at the end of the U-Net (peak memory; forward hooks do not fire on this call)."""
        return self._from_first_level(self.conv0(costs.pop()))

    def _from_first_level(self, skip0: Tensor) -> Tensor:
        skip1 = self.down1(skip0)
        skip2 = self.down2(skip1)
        x = self.down3(skip2)
        if _inference(self):  # in place: no extra volume per level
            x = skip2.add_(_crop_to(self.up2(x), skip2))
            del skip2
            x = skip1.add_(_crop_to(self.up1(x), skip1))
            del skip1
            return skip0.add_(_crop_to(self.up0(x), skip0))
        x = skip2 + _crop_to(self.up2(x), skip2)
        x = skip1 + _crop_to(self.up1(x), skip1)
        return skip0 + _crop_to(self.up0(x), skip0)
