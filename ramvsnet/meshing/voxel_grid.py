"""An axis-aligned world voxel grid: its placement and the centres of its voxels."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

_log = logging.getLogger(__name__)

__all__ = ["VoxelGrid", "grid_around"]


@dataclass(frozen=True)
class VoxelGrid:
    """Voxel (i, j, k) has its centre at ``origin + voxel · (i, j, k)``, world coordinates, scene units.

    Attributes:
        origin: (3,) centre of voxel (0, 0, 0).
        voxel: edge length, scene units.
        shape: (X, Y, Z) voxel counts.
    """

    origin: np.ndarray
    voxel: float
    shape: tuple[int, int, int]

    @property
    def count(self) -> int:
        """X·Y·Z, the number of voxels."""
        return int(np.prod(self.shape))

    def centres(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(stop − start, 3) float64 centres of the voxels with flat indices start … stop − 1, C order (k fastest);
        all X·Y·Z of them by default."""
        stop = self.count if stop is None else min(stop, self.count)
        flat = np.arange(start, max(stop, start), dtype=np.int64)
        index = np.stack(np.unravel_index(flat, self.shape), axis=1)  # (n, 3) voxel indices
        return np.asarray(self.origin, np.float64)[None] + self.voxel * index


def grid_around(points: np.ndarray, voxel: float, margin: float, max_voxels: int) -> VoxelGrid:
    """The grid covering the bounding box of ``points`` (N, 3) plus ``margin``, at ``voxel`` spacing, coarsened
    (with a warning) when it would exceed ``max_voxels``."""
    low = points.min(axis=0) - margin
    high = points.max(axis=0) + margin
    extent = high - low
    count = np.prod(np.ceil(extent / voxel) + 1)
    if count > max_voxels:
        coarser = float((np.prod(extent) / max_voxels) ** (1 / 3)) * 1.01
        _log.warning(f"a {voxel:g}-unit grid would need {int(count)} voxels (more than {max_voxels}); using "
                     f"{coarser:.4g}-unit voxels instead")
        voxel = coarser
    shape = tuple(int(math.ceil(e / voxel)) + 1 for e in extent)
    return VoxelGrid(origin=low.astype(np.float64), voxel=float(voxel), shape=shape)  # type: ignore[arg-type]
