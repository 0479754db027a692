"""CasMVSNet's 3D U-Net cost regularisation, returning the shared trunk feature.

Levels of b, 2b, 4b, 8b channels (b = 8: 8/16/32/64), three stride-2 3×3×3 conv levels down, three stride-2
transposed convs up with additive skips. The output is the trunk feature (B, b, D, H, W) at the input's resolution;
the probability and distance heads (``heads.py``) both read it, so the distance branch costs one small head rather
than a second U-Net (a separate U-Net would roughly double the regularisation time and memory).

Any D, H, W work: a transposed conv gives 2·ceil(n/2) ≥ n along each axis and is cropped to the skip's size.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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


#: At inference the U-Net's last transposed conv adds into the first level's volume in chunks of input planes whose
#: output is about this size (:func:`_add_upsampled`), so its full-size output (84 MB at stage 3 of 512×640, and a
#: second one while oneDNN converts it out of its blocked layout) never exists whole.
UPSAMPLE_CHUNK_BYTES = 32 << 20


def _add_upsampled(up: DeconvBnReLU3d, x: Tensor, skip: Tensor, chunk_bytes: int) -> Tensor:
    """``skip += crop(up(x))`` in place, a chunk of x's planes at a time (inference only).

    A 3×3×3 stride-2 transposed conv (padding 1, output padding 1) gives output planes 2a … 2b − 1 from input
    planes a … b alone, so each chunk of input planes [a, b) runs with plane b as well and keeps its first 2(b − a)
    output planes; the last chunk keeps all of its own. The sum is :func:`forward`'s to round-off.
    """
    d_in = x.shape[2]
    d_out, h, w = skip.shape[-3:]
    plane_bytes = skip[:, :, :1].numel() * skip.element_size()
    per_chunk = max(1, chunk_bytes // max(1, 2 * plane_bytes))
    if per_chunk >= d_in:
        return skip.add_(_crop_to(up(x), skip))
    layout = torch.channels_last_3d if x.is_contiguous(memory_format=torch.channels_last_3d) else None
    for start in range(0, d_in, per_chunk):
        stop = min(d_in, start + per_chunk)
        upper = min(d_in, stop + 1)  # with the next plane, which the last kept outputs also read
        part = x[:, :, start:upper]
        part = part.contiguous(memory_format=layout) if layout is not None else part.contiguous()
        piece = up(part)
        kept = 2 * (stop - start) if upper > stop else piece.shape[2]
        first, last = 2 * start, min(d_out, 2 * start + kept)
        if last > first:
            skip[:, :, first:last].add_(piece[:, :, : last - first, :h, :w])
        del piece, part
    return skip


def _crop_to(x: Tensor, like: Tensor) -> Tensor:
    d, h, w = like.shape[-3:]
    if x.shape[-3:] == like.shape[-3:]:
        return x
    return x[..., :d, :h, :w]


@dataclass(frozen=True)
class PlaneChunks:
    """A cost volume (B, C_in, D, H, W) given a chunk of planes at a time, for :meth:`CostRegularization.consume`.

    Attributes:
        build: ``build(start, stop)`` → (B, C_in, stop − start, H, W), the cost at planes [start, stop).
        num_planes: D.
        chunk_planes: planes per chunk (≥ 1).
    """

    build: Callable[[int, int], Tensor]
    num_planes: int
    chunk_planes: int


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

    def takes_plane_chunks(self) -> bool:
        """Whether :meth:`consume` accepts a :class:`PlaneChunks` cost now (eval mode without autograd)."""
        return _inference(self)

    def consume(self, costs: list[Tensor | PlaneChunks]) -> Tensor:
        """:meth:`forward` on the one cost in ``costs``, which it pops: the cost is freed once the first conv has
        read it, not at the end of the U-Net (peak memory; forward hooks do not fire on this call).

        A :class:`PlaneChunks` cost (inference only) never exists whole: the first conv reads it a chunk of
        planes at a time, each chunk with its neighbouring planes (carried over from the previous chunk; zeros
        beyond the volume's ends, the conv's own padding), so the result is :meth:`forward`'s.
        """
        cost = costs.pop()
        first = self._first_level_in_chunks(cost) if isinstance(cost, PlaneChunks) else self.conv0(cost)
        del cost  # before the deeper levels run
        return self._from_first_level(first)

    def _first_level_in_chunks(self, chunks: PlaneChunks) -> Tensor:
        """conv0 over a cost given in plane chunks: (B, b, D, H, W), channels-last-3d."""
        if not self.takes_plane_chunks():
            raise RuntimeError("a cost in plane chunks is for inference (eval mode, no autograd)")
        conv = self.conv0[0]
        weight, bias = fold_batch_norm(conv.weight, self.conv0[1])
        d = chunks.num_planes
        out: Tensor | None = None
        carried: Tensor | None = None  # the two planes before the next chunk's new ones
        for start in range(0, d, chunks.chunk_planes):
            stop = min(d, start + chunks.chunk_planes)
            fresh_start = start if carried is None else start + 1
            parts = [] if carried is None else [carried]
            if fresh_start < min(d, stop + 1):
                parts.append(chunks.build(fresh_start, min(d, stop + 1)))
            if carried is None:
                parts.insert(0, torch.zeros_like(parts[0][:, :, :1]))
            if stop == d:
                parts.append(torch.zeros_like(parts[0][:, :, :1]))
            window = torch.cat(parts, dim=2) if len(parts) > 1 else parts[0]  # planes [start − 1, stop + 1)
            del parts
            piece = conv3d_relu(window, weight, bias, 1, (0, 1, 1))
            if out is None:
                b, c, _, h, w = piece.shape
                out = piece.new_empty((b, d, h, w, c)).permute(0, 4, 1, 2, 3)
            out[:, :, start:stop] = piece
            carried = window[:, :, -2:].clone()  # not a view: the window's storage goes now
            del window, piece
        return out

    def _from_first_level(self, skip0: Tensor) -> Tensor:
        skip1 = self.down1(skip0)
        skip2 = self.down2(skip1)
        x = self.down3(skip2)
        if _inference(self):  # in place: no extra volume per level
            x = skip2.add_(_crop_to(self.up2(x), skip2))
            del skip2
            x = skip1.add_(_crop_to(self.up1(x), skip1))
            del skip1
            return _add_upsampled(self.up0, x, skip0, UPSAMPLE_CHUNK_BYTES)
        x = skip2 + _crop_to(self.up2(x), skip2)
        x = skip1 + _crop_to(self.up1(x), skip1)
        return skip0 + _crop_to(self.up0(x), skip0)
