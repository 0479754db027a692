"""Ground truth at each cascade stage's resolution, consistent with the stride convention.

A stage at 1/s of the input comes from stride-2 convolutions, so its pixel j sits at input pixel s·j
(docs/ARCHITECTURE.md). Its GT depth is therefore the full-resolution GT *sampled* at pixels s·j (nearest,
no averaging: an average across a depth discontinuity would invent a surface in mid-air), and its
intrinsics are ``scale_intrinsics_for_stride(K, s)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ramvsnet.errors import InputError
from ramvsnet.geometry.projection import scale_intrinsics_for_stride

__all__ = ["StageTarget", "stage_stride", "stage_target", "valid_depth_mask"]


@dataclass
class StageTarget:
    """GT of one stage.

    Attributes:
        depth: (B, H_s, W_s) GT depth, scene units; 0 where not valid (never NaN).
        mask: (B, H_s, W_s) bool, True where ``depth`` is valid.
        intrinsics: (B, 3, 3) intrinsics of the stage's pixel grid.
        stride: s, the stage's pixel j sits at full-resolution pixel s·j.
    """

    depth: Tensor
    mask: Tensor
    intrinsics: Tensor
    stride: int


def valid_depth_mask(depth_gt: Tensor, mask: Tensor | None) -> Tensor:
    """(B, H, W) bool: ``mask`` (if given) and a finite, positive depth (0 or non-finite = no GT)."""
    finite = torch.isfinite(depth_gt) & (depth_gt > 0)
    return finite if mask is None else finite & mask.bool()


def stage_stride(full_size: tuple[int, int], stage_size: tuple[int, int]) -> int:
    """Integer stride s with ``ceil(H / s) == H_s`` and ``ceil(W / s) == W_s`` (stride-2 convs, padding k//2).

    Raises:
        ValueError: when no integer stride maps the full size onto the stage size (a programming error).
    """
    (h, w), (hs, ws) = full_size, stage_size
    stride = max(1, round(h / hs))
    if -(-h // stride) != hs or -(-w // stride) != ws:
        raise ValueError(f"stage size {hs}×{ws} is not a strided copy of the GT size {h}×{w}")
    return stride


def stage_target(depth_gt: Tensor | None, mask: Tensor | None, intrinsics: Tensor,
                 stage_size: tuple[int, int]) -> StageTarget:
    """GT depth, mask and intrinsics of one stage.

    Args:
        depth_gt: (B, H, W) full-resolution GT depth of the reference view, scene units; 0 or
            non-finite where unknown.
        mask: (B, H, W) bool or None (then validity comes from ``depth_gt`` alone).
        intrinsics: (B, 3, 3) intrinsics of the full-resolution grid.
        stage_size: (H_s, W_s) of the stage.

    Returns:
        :class:`StageTarget` with the GT at pixels s·j.

    Raises:
        InputError: when there is no GT depth (a batch without ``depth_gt`` cannot be supervised).
    """
    if depth_gt is None:
        raise InputError("batch", "depth_gt", "training needs ground-truth depth maps (depths/*.pfm)")
    stride = stage_stride((int(depth_gt.shape[-2]), int(depth_gt.shape[-1])), stage_size)
    valid = valid_depth_mask(depth_gt, mask)[:, ::stride, ::stride]
    depth = depth_gt[:, ::stride, ::stride]
    depth = torch.where(valid, depth, torch.zeros((), dtype=depth.dtype, device=depth.device))
    stage_intrinsics = scale_intrinsics_for_stride(intrinsics, stride)
    return StageTarget(depth.contiguous(), valid.contiguous(), stage_intrinsics, stride)
