"""2D feature pyramid shared by all views (CasMVSNet layout).

Bottom-up: conv-BN-ReLU blocks 3→8 (full resolution), 8→16 (a stride-2 5×5 conv, 1/2), 16→32 (a stride-2 5×5
conv, 1/4). Top-down: the 1/4 map is upsampled (nearest, ×2) and added to a 1×1 lateral projection of the finer
bottom-up map, twice. Output heads give 32 channels at 1/4, 16 at 1/2 and 8 at full resolution (as in the paper).

Stride convention (docs/ARCHITECTURE.md): stride-2 convolutions with padding k//2 put feature pixel j at input
pixel 2j, so the 1/s maps use ``scale_intrinsics_for_stride(K, s)``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ramvsnet.models.regularization import fold_batch_norm


class ConvBnReLU2d(nn.Sequential):
    """Conv2d (no bias) → BatchNorm2d → ReLU; padding k//2 keeps the stride convention.

    In eval mode without autograd the BatchNorm is folded into the conv and the ReLU runs in place.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=kernel_size // 2, bias=False),
            nn.BatchNorm2d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: Tensor) -> Tensor:
        if self.training or torch.is_grad_enabled():
            return super().forward(x)
        conv = self[0]
        weight, bias = fold_batch_norm(conv.weight, self[1])
        return F.relu_(F.conv2d(x, weight, bias, conv.stride, conv.padding))


class BottomUpEncoder(nn.Module):
    """The bottom-up path: (B, 3, H, W) → 8 ch at 1, 16 ch at 1/2, 32 ch at 1/4.

    ``feedback`` (used by the Recursive Feature Pyramid) is an optional tuple of three tensors added to the output of
    each level's first block before the rest of the level runs (shapes of the level outputs).
    """

    channels = (8, 16, 32)

    def __init__(self) -> None:
        super().__init__()
        self.level0 = nn.ModuleList([ConvBnReLU2d(3, 8), ConvBnReLU2d(8, 8)])
        self.level1 = nn.ModuleList([ConvBnReLU2d(8, 16, 5, stride=2), ConvBnReLU2d(16, 16), ConvBnReLU2d(16, 16)])
        self.level2 = nn.ModuleList([ConvBnReLU2d(16, 32, 5, stride=2), ConvBnReLU2d(32, 32), ConvBnReLU2d(32, 32)])

    def forward(self, image: Tensor, feedback: tuple[Tensor, Tensor, Tensor] | None = None
                ) -> tuple[Tensor, Tensor, Tensor]:
        """Returns (full: (B, 8, H, W), half: (B, 16, H/2, W/2), quarter: (B, 32, H/4, W/4))."""
        outputs = []
        x = image
        for i, level in enumerate((self.level0, self.level1, self.level2)):
            x = level[0](x)
            if feedback is not None:
                x = x + feedback[i]
            for block in level[1:]:
                x = block(x)
            outputs.append(x)
        return outputs[0], outputs[1], outputs[2]


def add_upsampled(coarse: Tensor, fine: Tensor, into_fine: bool = False) -> Tensor:
    """``fine + F.interpolate(coarse, size=fine's (H, W), mode="nearest")``, the same numbers.

    Args:
        coarse: (B, C, h, w); fine: (B, C, H, W), typically H = 2h and W = 2w.
        into_fine: write the sum into ``fine``'s memory where the 2×2 path below applies (for a caller that owns
            ``fine`` and is done with it, e.g. the inference pyramid; by default not in place, since forward hooks
            may hold ``fine``).

    Where (H, W) = (2h, 2w) and ``fine`` is contiguous or channels-last, the coarse map is broadcast over the 2×2
    blocks of ``fine`` instead of being upsampled first, so no upsampled (B, C, H, W) intermediate is written and
    read back; the sum keeps ``fine``'s layout. Any other size or layout takes ``F.interpolate``.
    """
    b, c, h, w = coarse.shape
    contiguous = fine.is_contiguous()
    if (fine.shape != (b, c, 2 * h, 2 * w) or fine.dtype != coarse.dtype
            or not (contiguous or fine.is_contiguous(memory_format=torch.channels_last))):
        return F.interpolate(coarse, size=fine.shape[-2:], mode="nearest") + fine
    if contiguous:
        blocks, spread = fine.view(b, c, h, 2, w, 2), coarse[:, :, :, None, :, None]
    else:  # channels-last, (B, H, W, C) in memory: the same with C last
        blocks = fine.permute(0, 2, 3, 1).view(b, h, 2, w, 2, c)
        spread = coarse.permute(0, 2, 3, 1)[:, :, None, :, None, :]
    total = blocks.add_(spread) if into_fine else blocks + spread
    if contiguous:
        return total.view(b, c, 2 * h, 2 * w)
    return total.view(b, 2 * h, 2 * w, c).permute(0, 3, 1, 2)


class TopDown(nn.Module):
    """The top-down path with lateral 1×1 connections and per-level output convolutions.

    Works at 32 internal channels; outputs ``feature_channels`` (coarse to fine) and also the internal 32-channel
    maps (the RFP feeds these back into a second bottom-up pass).
    """

    inner_channels = 32

    def __init__(self, feature_channels: tuple[int, int, int] = (32, 16, 8)) -> None:
        super().__init__()
        c = self.inner_channels
        self.lateral_half = nn.Conv2d(16, c, 1)
        self.lateral_full = nn.Conv2d(8, c, 1)
        self.out_quarter = nn.Conv2d(c, feature_channels[0], 1, bias=False)
        self.out_half = nn.Conv2d(c, feature_channels[1], 3, padding=1, bias=False)
        self.out_full = nn.Conv2d(c, feature_channels[2], 3, padding=1, bias=False)

    def forward(self, full: Tensor, half: Tensor, quarter: Tensor
                ) -> tuple[tuple[Tensor, Tensor, Tensor], tuple[Tensor, Tensor, Tensor]]:
        """Args: the bottom-up maps. Returns (outputs coarse→fine, internal maps full→coarse)."""
        inner_quarter = quarter
        inner_half = add_upsampled(inner_quarter, self.lateral_half(half))
        inner_full = add_upsampled(inner_half, self.lateral_full(full))
        outputs = (self.out_quarter(inner_quarter), self.out_half(inner_half), self.out_full(inner_full))
        return outputs, (inner_full, inner_half, inner_quarter)

    def outputs(self, full: Tensor, half: Tensor, quarter: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The outputs of :meth:`forward` alone (coarse→fine), the same numbers up to float round-off.

        In inference (eval, no autograd) with the full map exactly twice the half map's size, the finest output
        is computed without its 32-channel full-resolution map (:func:`finest_output`); elsewhere this is
        :meth:`forward`."""
        b, _, h, w = half.shape
        if self.training or torch.is_grad_enabled() or full.shape[-2:] != (2 * h, 2 * w):
            return self.forward(full, half, quarter)[0]
        inner_half = add_upsampled(quarter, self.lateral_half(half), into_fine=True)
        out_quarter, out_half = self.out_quarter(quarter), self.out_half(inner_half)
        fine = finest_output(inner_half, full, self.lateral_full, self.out_full, scratch=True)
        return out_quarter, out_half, fine


def _phase_rows(phase: int) -> Tensor:
    """(2, 3): which of a 3-tap kernel's taps fall on each of the 2 coarse rows read by output row 2j + phase of
    a nearest-×2 upsampled map (coarse rows j − 1, j for phase 0; j, j + 1 for phase 1)."""
    return torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]] if phase == 0 else [[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


def finest_output(coarse: Tensor, fine: Tensor, lateral: nn.Conv2d, out: nn.Conv2d, scratch: bool = False) -> Tensor:
    """``out(upsample×2(coarse) + lateral(fine))`` without the (B, 32, H, W) map in between, for inference.

    Args:
        coarse: (B, C, h, w), the internal map one level up; fine: (B, C_f, 2h, 2w), the bottom-up map;
        lateral: 1×1 conv C_f → C with bias; out: 3×3 conv C → C_o, padding 1, no bias.
        scratch: the caller is done with ``coarse``: the lateral bias is added into it in place, not into a copy.

    Returns (B, C_o, 2h, 2w) in ``fine``'s memory layout. Both parts are linear, so the sum splits:
    - ``out ∘ lateral`` without its bias is one 3×3 conv C_f → C_o with the composed weight;
    - ``out`` of the upsampled map plus the lateral bias (a constant, so it can be added before the upsampling:
      zero padding then treats both parts as before) is, for each of the four output phases (row and column
      parity), a 2×2 conv of the coarse map with the 3×3 taps summed onto the coarse pixels they read: one
      2×2 conv (padding 1) with 4·C_o outputs, each phase read at its offset.
    2.25× fewer multiplies for the upsampled part, and the lateral's C channels at full resolution are never
    written; the numbers differ from the direct path by float round-off only (summation order).
    """
    w3 = out.weight  # (C_o, C, 3, 3)
    w1 = lateral.weight[:, :, 0, 0]  # (C, C_f)
    composed = torch.einsum("omyx,mi->oiyx", w3, w1).contiguous()  # (C_o, C_f, 3, 3)
    phases = [torch.einsum("ry,cx,omyx->omrc", _phase_rows(a).to(w3), _phase_rows(b).to(w3), w3)
              for a in (0, 1) for b in (0, 1)]  # each (C_o, C, 2, 2)
    bias = lateral.bias.view(1, -1, 1, 1)
    shifted = coarse.add_(bias) if scratch else coarse + bias
    phase_maps = F.conv2d(shifted, torch.cat(phases).contiguous(), None, 1, 1)  # (B, 4·C_o, h + 1, w + 1)
    result = F.conv2d(fine, composed, None, 1, 1)  # (B, C_o, 2h, 2w)
    b, c_o, height, width = result.shape
    h, w = height // 2, width // 2
    channels_last = result.is_contiguous(memory_format=torch.channels_last) and not result.is_contiguous()
    if channels_last:
        grid = result.permute(0, 2, 3, 1).view(b, h, 2, w, 2, c_o)  # (B, h, row phase, w, column phase, C_o)
        parts = phase_maps.permute(0, 2, 3, 1)  # (B, h + 1, w + 1, 4·C_o), a view
        for k, (a, bb) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            grid[:, :, a, :, bb, :] += parts[:, a:a + h, bb:bb + w, k * c_o:(k + 1) * c_o]
        return result
    result = result.contiguous()
    grid = result.view(b, c_o, h, 2, w, 2)
    for k, (a, bb) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        grid[:, :, :, a, :, bb] += phase_maps[:, k * c_o:(k + 1) * c_o, a:a + h, bb:bb + w]
    return result


class FeaturePyramid(nn.Module):
    """CasMVSNet's FPN: one image → features at 1/4, 1/2 and 1 of its resolution.

    Args:
        feature_channels: output channels coarse to fine (paper: 32, 16, 8).
    """

    def __init__(self, feature_channels: tuple[int, int, int] = (32, 16, 8)) -> None:
        super().__init__()
        self.encoder = BottomUpEncoder()
        self.top_down = TopDown(feature_channels)

    def forward(self, image: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Args: image (B, 3, H, W) normalised. Returns ((B, C1, H/4, W/4), (B, C2, H/2, W/2), (B, C3, H, W))."""
        return self.top_down.outputs(*self.encoder(image))
