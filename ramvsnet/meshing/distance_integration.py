"""Integrating predicted signed-distance volumes of many views into one world voxel grid.

Each view's last-stage volume holds, for every pixel, D hypothesis depths d_0 < … < d_{D−1} (uniform spacing Δ per
pixel) and the predicted S_i = tanh(dist_i / τ), τ = ``sdf_scale_planes`` · Δ (docs/ARCHITECTURE.md), dist > 0 in
front of the surface. For a voxel centre seen by the view at pixel (u, v) (nearest) and camera depth z:

- z inside [d_0, d_{D−1}]: S interpolated linearly along the ray, distance = τ · atanh(S), clipped to ±truncation;
- z in front of d_0: free space, distance = dist(d_0) + (d_0 − z), clipped to +truncation: continuous at the
  window's near end (a flat +truncation there would pull the zero crossing of the average towards the views whose
  window starts just in front of the surface);
- z behind d_{D−1}, where the window's far end already lies behind the surface (dist(d_{D−1}) < 0): distance =
  dist(d_{D−1}) − (z − d_{D−1}) down to −truncation, the band behind the surface that a TSDF integrates too;
  further back, or behind a window that never crossed the surface: not observed by this view;
- outside the image: not observed by this view;
- the pixel is outside the view's ``masks`` entry (e.g. rejected by the point-cloud fusion's consistency checks,
  as the TSDF baseline's depth maps are): not observed by this view either, so unreliable pixels (silhouettes,
  occlusions, failed matches) neither add surface nor carve free space.

The grid keeps the running mean distance and the observation count (weight). A loop over views remains (each step
is vectorised over all voxels), so memory stays at a few grid-sized arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ramvsnet.inference.run_folder import MAX_SDF_MAGNITUDE, StageVolumes
from ramvsnet.meshing.voxel_grid import VoxelGrid

__all__ = ["DistanceGrid", "integrate_distance_volumes"]


@dataclass(frozen=True)
class DistanceGrid:
    """grid: placement; distance: (X, Y, Z) float32 mean signed distance, scene units; weight: (X, Y, Z)
    float32 number of views that observed the voxel; truncation: the clip distance."""

    grid: VoxelGrid
    distance: np.ndarray
    weight: np.ndarray
    truncation: float


def integrate_distance_volumes(volumes: list[StageVolumes], intrinsics: np.ndarray, extrinsics: np.ndarray,
                               grid: VoxelGrid, truncation: float, sdf_scale_planes: float = 10.0,
                               progress: bool = False, masks: np.ndarray | None = None) -> DistanceGrid:
    """Integrate the views' distance volumes into ``grid``.

    Args:
        volumes: per view, its last-stage volumes: sdf (D, H, W) tanh range, hypotheses (D, H, W) increasing.
        intrinsics: (V, 3, 3) for the volumes' (H, W) grid; extrinsics: (V, 4, 4) world→camera.
        grid: the world voxel grid.
        truncation: distances are clipped to ±truncation (scene units); free space gets +truncation.
        sdf_scale_planes: τ in hypothesis spacings.
        progress: show a progress bar over views.
        masks: optional (V, H, W) bool, the pixels each view may contribute; None = every pixel.

    Returns:
        The :class:`DistanceGrid`.
    """
    centres = torch.from_numpy(grid.centres()).double()  # (N, 3)
    n = centres.shape[0]
    total = torch.zeros(n, dtype=torch.float64)
    count = torch.zeros(n, dtype=torch.float64)
    order = range(len(volumes))
    if progress:
        from tqdm import tqdm

        order = tqdm(order, desc="integrate", unit="view")
    for view in order:  # loop over views; each step is vectorised over all voxels
        stage = volumes[view]
        if stage.sdf is None:
            raise ValueError("distance integration needs sdf volumes")
        sdf = torch.from_numpy(stage.sdf).double()
        hypo = torch.from_numpy(stage.hypotheses).double()
        d, h, w = sdf.shape
        e = torch.from_numpy(extrinsics[view]).double()
        k = torch.from_numpy(intrinsics[view]).double()
        cam = centres @ e[:3, :3].T + e[:3, 3]
        z = cam[:, 2]
        front = z > 1e-6
        pix = cam @ k.T
        safe = torch.where(front, pix[:, 2], 1.0)
        u = torch.round(pix[:, 0] / safe)
        v = torch.round(pix[:, 1] / safe)
        seen = front & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        index = torch.where(seen, v * w + u, 0).long()
        if masks is not None:
            seen &= torch.from_numpy(np.ascontiguousarray(masks[view])).reshape(-1)[index]
        first = hypo[0].reshape(-1)[index]
        spacing = (hypo[1] - hypo[0]).reshape(-1)[index].clamp_min(1e-12)
        t = (z - first) / spacing
        inside = seen & (t >= 0) & (t <= d - 1)
        free = seen & (t < 0)
        lo = t.clamp(0, d - 1).floor().clamp(max=d - 2).long()
        frac = (t.clamp(0, d - 1) - lo).clamp(0, 1)
        column = sdf.reshape(d, -1)
        s_lo = column[lo, index]
        s_hi = column[lo + 1, index]
        s = (s_lo + frac * (s_hi - s_lo)).clamp(-MAX_SDF_MAGNITUDE, MAX_SDF_MAGNITUDE)
        dist = torch.atanh(s) * sdf_scale_planes * spacing  # at z, or at the window's nearer end outside it
        offset = (t - t.clamp(0, d - 1)) * spacing  # how far z lies beyond the window (< 0 in front of it)
        extended = dist - offset  # one unit of distance per unit of depth outside the window
        band = seen & (t > d - 1) & (dist < 0) & (extended > -truncation)  # behind the surface, within truncation
        value = torch.where(inside, dist, extended).clamp(-truncation, truncation)
        used = inside | free | band
        total += torch.where(used, value, 0.0)
        count += used.double()
    mean = torch.where(count > 0, total / count.clamp_min(1), truncation)
    shape = grid.shape
    return DistanceGrid(grid=grid, distance=mean.reshape(shape).float().numpy(),
                        weight=count.reshape(shape).float().numpy(), truncation=float(truncation))
