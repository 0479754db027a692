"""Geometric consistency as a list of levels: static (Gipuma-style) and dynamic (D2HC-RMVSNet-style).

A level is (min_views, max_reproj_px, max_rel_depth): a source view *agrees* with a reference pixel at that level
when its round trip (:mod:`ramvsnet.pointcloud.consistency`) has reprojection error < max_reproj_px and relative
depth difference < max_rel_depth. The pixel *passes* the level when at least ``min_views`` sources agree.

- Static consistency is one level, e.g. (3, 1 px, 0.01).
- Dynamic consistency (D2HC-RMVSNet) is a ladder: few agreeing views suffice when the agreement is tight, more are
  needed as the thresholds loosen. The default ladder is level i = 2…10: (i views, i/4 px, i/1300).

A pixel is kept when it passes any level. Its fused depth is the mean of its own depth and the reprojected depths
of the sources that agree at the *strictest* level it passes (the first in the list, which is ordered from tight to
loose thresholds), divided by 1 + the number of those sources. (Public dynamic-fusion code averages with the
loosest level's mask instead, mixing in sources that failed the level that admitted the pixel.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch only where the torch path runs: the native fusion imports this module without it
    from torch import Tensor

    from ramvsnet.pointcloud.consistency import Reprojection

__all__ = ["ConsistencyLevel", "ConsistencyResult", "apply_levels", "dynamic_levels", "static_levels"]


@dataclass(frozen=True)
class ConsistencyLevel:
    """min_views sources must agree within max_reproj_px pixels and max_rel_depth relative depth."""

    min_views: int
    max_reproj_px: float
    max_rel_depth: float

    def __post_init__(self) -> None:
        if self.min_views < 1 or self.max_reproj_px <= 0 or self.max_rel_depth <= 0:
            raise ValueError(f"invalid consistency level {self}")


def static_levels(min_views: int = 3, max_reproj_px: float = 1.0, max_rel_depth: float = 0.01
                  ) -> tuple[ConsistencyLevel, ...]:
    """The single level of photometric-plus-geometric (Gipuma-style) fusion."""
    return (ConsistencyLevel(min_views, max_reproj_px, max_rel_depth),)


def dynamic_levels(first: int = 2, last: int = 10, px_step: float = 0.25, rel_step: float = 1 / 1300
                   ) -> tuple[ConsistencyLevel, ...]:
    """D2HC-RMVSNet's ladder: level i in first…last = (i views, i·px_step px, i·rel_step), tight to loose."""
    return tuple(ConsistencyLevel(i, i * px_step, i * rel_step) for i in range(first, last + 1))


@dataclass(frozen=True)
class ConsistencyResult:
    """Outcome of :func:`apply_levels` for the M pixels of a :class:`Reprojection`.

    Attributes:
        mask: (M,) bool, the pixel passes some level.
        depth: (M,) fused depth (0 where not kept), scene units.
        level: (M,) int64 index of the strictest passed level, −1 where none.
        agreeing: (M,) int64 number of sources averaged (those agreeing at that level), 0 where none.
    """

    mask: Tensor
    depth: Tensor
    level: Tensor
    agreeing: Tensor


def apply_levels(ref_depth: Tensor, reprojection: Reprojection, levels: tuple[ConsistencyLevel, ...]
                 ) -> ConsistencyResult:
    """Apply consistency levels to the checked pixels of one reference view, vectorised over pixels and sources.

    Args:
        ref_depth: (M,) reference depth at ``reprojection.pixels``, scene units.
        reprojection: round trips through S sources, each field (S, M).
        levels: tight to loose; the first passed level decides which sources are averaged.

    Returns:
        A :class:`ConsistencyResult`.
    """
    import torch

    if not levels:
        raise ValueError("at least one consistency level is needed")
    allowed = ref_depth > 0
    level = torch.full(ref_depth.shape, -1, dtype=torch.int64, device=ref_depth.device)
    chosen = torch.zeros_like(reprojection.depth, dtype=torch.bool)  # (S, M) sources of the chosen level
    for index, lvl in enumerate(levels):  # a handful of levels; everything inside is vectorised
        agree = (reprojection.error_px < lvl.max_reproj_px) & (reprojection.rel_depth < lvl.max_rel_depth)
        agree &= reprojection.valid
        passes = allowed & (agree.sum(dim=0) >= lvl.min_views) & (level < 0)
        level = torch.where(passes, torch.full_like(level, index), level)
        chosen |= agree & passes.unsqueeze(0)
    mask = level >= 0
    count = chosen.sum(dim=0)
    total = ref_depth + torch.where(chosen, reprojection.depth, 0.0).sum(dim=0)
    depth = torch.where(mask, total / (count + 1).to(ref_depth.dtype), 0.0)
    return ConsistencyResult(mask=mask, depth=depth, level=level, agreeing=torch.where(mask, count, 0))
