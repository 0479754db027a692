"""Smoothing an integrated distance grid over its observed voxels before the surface is extracted.

Each voxel's median over the views (:mod:`ramvsnet.meshing.distance_integration`) is an independent estimate: a
voxel samples every view at its nearest pixel, so the pixel-level noise of the predicted distances reaches the
grid voxel by voxel, and marching cubes turns it into a rough surface. :func:`smooth_distance` replaces each
observed voxel's distance by the Gaussian-weighted mean of the observed voxels around it (normalised convolution,
Knutsson and Westin 1993): unobserved voxels neither take part nor change, so the smoothing never pulls the
surface towards the +truncation fill of unseen space. It is the cheapest stand-in for the smoothness term of
variational range-image integration (the TV term of Zach, Pock and Bischof 2007). A Gaussian keeps a linear
distance field (a plane) unchanged wherever the kernel lies inside the observed voxels; it rounds edges and thin
parts at the scale of σ.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ramvsnet.meshing.distance_integration import DistanceGrid

__all__ = ["KERNEL_RADIUS_SIGMAS", "smooth_distance"]

#: The Gaussian is cut at this many σ (scipy's ``truncate``): at σ ≈ 0.7 voxels a 3×3×3 kernel.
KERNEL_RADIUS_SIGMAS = 2.0


def smooth_distance(grid: DistanceGrid, sigma_voxels: float) -> DistanceGrid:
    """``grid`` with each observed voxel's distance (weight > 0) replaced by the Gaussian-weighted mean (σ =
    ``sigma_voxels`` voxels, every axis) of the observed voxels' distances around it; unobserved voxels and the
    weights are kept as they are. ``sigma_voxels`` 0 returns ``grid`` itself.

    Raises:
        ValueError: ``sigma_voxels`` negative or not finite.
    """
    from scipy.ndimage import gaussian_filter

    if not (np.isfinite(sigma_voxels) and sigma_voxels >= 0):
        raise ValueError(f"sigma_voxels must be finite and ≥ 0, not {sigma_voxels}")
    if sigma_voxels == 0:
        return grid
    observed = grid.weight > 0
    share = gaussian_filter(observed.astype(np.float32), sigma_voxels, truncate=KERNEL_RADIUS_SIGMAS)
    total = gaussian_filter(np.where(observed, grid.distance, 0).astype(np.float32), sigma_voxels,
                            truncate=KERNEL_RADIUS_SIGMAS)
    np.divide(total, np.maximum(share, 1e-6), out=total)  # share ≥ the centre's own weight wherever observed
    distance = np.where(observed, total, grid.distance).astype(np.float32)
    return dataclasses.replace(grid, distance=distance)
