"""Depth hypotheses of the cascade (CasMVSNet sampling; the paper: 64/32/8 planes, interval ratios 4/2/1).

Stage 1 sweeps the scene's [depth_min, depth_max] uniformly. Later stages centre ``num`` planes on the
previous stage's depth (detached, upsampled to the stage's grid) with spacing ``ratio_s × base_interval``,
where ``base_interval = (depth_max − depth_min) / ((num_stage1 − 1) · ratio_stage1)``, so stage 1's own
spacing is ``ratio_1 × base``.

Upsampling follows the stride convention of docs/ARCHITECTURE.md: coarse pixel j sits at fine pixel
stride·j, so fine pixel x reads the coarse map at x / stride (bilinear, clamped at the border).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["base_interval", "refined_hypotheses", "stage1_hypotheses", "upsample_depth"]


def base_interval(depth_min: Tensor, depth_max: Tensor, num_stage1: int, ratio_stage1: float) -> Tensor:
    """Base hypothesis spacing; stage s uses ``ratio_s × base``.

    Args:
        depth_min, depth_max: (B,) scene depth range, scene units.
        num_stage1: number of stage-1 planes (≥ 2).
        ratio_stage1: stage-1 interval ratio (4 in the paper).

    Returns:
        (B,) ``(depth_max − depth_min) / ((num_stage1 − 1) · ratio_stage1)``, scene units.
    """
    if num_stage1 < 2:
        raise ValueError(f"num_stage1 must be at least 2, got {num_stage1}")
    return (depth_max - depth_min) / ((num_stage1 - 1) * ratio_stage1)


def stage1_hypotheses(depth_min: Tensor, depth_max: Tensor, num: int, height: int, width: int) -> Tensor:
    """Uniform fronto-parallel planes from depth_min to depth_max inclusive.

    Args:
        depth_min, depth_max: (B,) scene units.
        num: number of planes D (≥ 2).
        height, width: the stage's pixel grid.

    Returns:
        (B, D, H, W), an expanded view (no per-pixel copy) of the (B, D) plane depths, in depth_min's dtype.
    """
    if num < 2:
        raise ValueError(f"num must be at least 2, got {num}")
    steps = torch.arange(num, device=depth_min.device, dtype=depth_min.dtype) / (num - 1)
    planes = depth_min[:, None] + (depth_max - depth_min)[:, None] * steps  # (B, D)
    planes[:, -1] = depth_max  # exact upper end despite round-off
    return planes[:, :, None, None].expand(-1, -1, height, width)


def _axis_stride(coarse: int, fine: int) -> float:
    """Integer stride that maps a coarse axis of ``coarse`` pixels onto ``fine`` pixels.

    ``fine // coarse`` when it divides; otherwise ``ceil(fine / coarse)``, which is the stride of padded
    strided convolutions (output size ``ceil(fine / stride)``).
    """
    if fine % coarse == 0:
        return float(fine // coarse)
    return float(math.ceil(fine / coarse))


def _lerp_axis(values: Tensor, dim: int, coarse_coords: Tensor) -> Tensor:
    """Linear interpolation of ``values`` along ``dim`` at (clamped) fractional coordinates."""
    size = values.shape[dim]
    coords = coarse_coords.clamp(0, size - 1)
    lo = coords.floor().long().clamp(max=size - 1)
    hi = (lo + 1).clamp(max=size - 1)
    weight = (coords - lo.to(coords.dtype)).to(values.dtype)
    shape = [1] * values.dim()
    shape[dim] = -1
    weight = weight.view(shape)
    a = values.index_select(dim, lo)
    b = values.index_select(dim, hi)
    return a + (b - a) * weight


def upsample_depth(depth: Tensor, height: int, width: int, *, stride: float | None = None) -> Tensor:
    """Bilinear upsampling of a depth map under the stride convention, clamped at the border.

    Fine pixel (x, y) reads the coarse map at (x / stride, y / stride). Not
    ``F.interpolate(align_corners=False)``, which is a quarter coarse pixel off under this convention
    (for stride 2).

    Args:
        depth: (B, h, w) coarse depth, scene units.
        height, width: fine grid H, W.
        stride: fine pixels per coarse pixel. Default: per axis ``H / h`` when it divides, else
            ``ceil(H / h)`` (the stride of padded strided convolutions); pass it for anything else.

    Returns:
        (B, H, W) in depth's dtype. Gradients flow to ``depth`` (callers detach where needed).
    """
    if depth.dim() != 3:
        raise ValueError(f"depth must be (B, h, w), got {tuple(depth.shape)}")
    _, h, w = depth.shape
    stride_y = stride if stride is not None else _axis_stride(h, height)
    stride_x = stride if stride is not None else _axis_stride(w, width)
    coord_dtype = torch.float64 if depth.dtype == torch.float64 else torch.float32
    ys = torch.arange(height, device=depth.device, dtype=coord_dtype) / stride_y
    xs = torch.arange(width, device=depth.device, dtype=coord_dtype) / stride_x
    rows = _lerp_axis(depth, 1, ys)  # (B, H, w)
    return _lerp_axis(rows, 2, xs)  # (B, H, W)


def refined_hypotheses(prev_depth: Tensor, num: int, interval: Tensor, depth_min: Tensor, depth_max: Tensor,
                       height: int, width: int, *, window: str = "clamped", upsampling: str = "stride") -> Tensor:
    """Planes of a refinement stage, centred on the previous stage's upsampled, detached depth.

    The window of ``num`` planes with spacing ``interval`` is centred on the upsampled depth and shifted
    (spacing kept) to lie inside [depth_min, depth_max]. When the window is wider than the range it starts
    at depth_min and the planes beyond depth_max are clamped to depth_max (all planes stay in range; the
    last ones coincide).

    alibaba/cascade-stereo's sampling (``window="cascade-stereo"``, for imported checkpoints): the planes run
    from c − num/2·interval to c + num/2·interval inclusive (spacing num·interval/(num − 1)) and are not
    confined to the range; ``upsampling="half-pixel"`` reads the previous depth with
    ``F.interpolate(mode="bilinear", align_corners=False)`` instead of the stride convention.

    Args:
        prev_depth: (B, h, w) previous stage's depth, scene units (detached here; no gradient reaches it).
        num: planes D of this stage (≥ 1).
        interval: (B,) spacing of this stage (``ratio_s × base_interval``), scene units.
        depth_min, depth_max: (B,) scene depth range.
        height, width: this stage's grid H, W.
        window: ``"clamped"`` (above) or ``"cascade-stereo"``.
        upsampling: ``"stride"`` (:func:`upsample_depth`) or ``"half-pixel"``.

    Returns:
        (B, D, H, W) increasing along D, in prev_depth's dtype.
    """
    if num < 1:
        raise ValueError(f"num must be at least 1, got {num}")
    if window not in ("clamped", "cascade-stereo") or upsampling not in ("stride", "half-pixel"):
        raise ValueError(f"unknown window {window!r} or upsampling {upsampling!r}")
    if upsampling == "half-pixel":
        centre = F.interpolate(prev_depth.detach()[:, None], size=(height, width), mode="bilinear",
                               align_corners=False)[:, 0]
    else:
        centre = upsample_depth(prev_depth.detach(), height, width)  # (B, H, W)
    dtype = centre.dtype
    if window == "cascade-stereo":
        if num < 2:
            raise ValueError(f"the cascade-stereo window needs at least 2 planes, got {num}")
        half_span = (0.5 * num) * interval.detach().to(dtype)[:, None, None]
        spacing = (2.0 * half_span) / (num - 1)
        offsets = torch.arange(num, device=centre.device, dtype=dtype)[None, :, None, None]
        return (centre - half_span)[:, None] + offsets * spacing[:, None]
    step = interval.detach().to(dtype)[:, None, None]
    low = depth_min.detach().to(dtype)[:, None, None]
    high = depth_max.detach().to(dtype)[:, None, None]
    span = step * (num - 1)
    start = centre - 0.5 * span
    start = torch.minimum(start, high - span)  # upper end inside the range
    start = torch.maximum(start, low)  # lower end wins when the window is wider than the range
    offsets = torch.arange(num, device=centre.device, dtype=dtype)[None, :, None, None]  # (1, D, 1, 1)
    planes = start[:, None] + offsets * step[:, None]
    return torch.minimum(planes, high[:, None])
