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

    def centres(self) -> np.ndarray:
        """(X·Y·Z, 3) float32 voxel centres, C order (k fastest)."""
        axes = [self.origin[a] + self.voxel * np.arange(self.shape[a]) for a in range(3)]
        grid = np.meshgrid(*axes, indexing="ij")
        return np.stack([g.reshape(-1) for g in grid], axis=1).astype(np.float32)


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
