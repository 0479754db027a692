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

The grid keeps, per voxel, the median of the observing views' distances (the mean of the two middle ones for an
even count) and the observation count (weight), both float32. The median is the minimiser of the summed absolute
deviations, the L1 data term of robust range-image integration (Zach, Pock and Bischof, ICCV 2007, without their
TV regulariser): one view whose window or mask went wrong near a voxel moves the median by at most one rank, where
it drags a mean by its whole error. ``aggregate="mean"`` keeps the plain mean (the first version's rule). On four
20-view 256×320 scenes the median's mesh is 0.007–0.037 mm better overall than the mean's with the shipped
weights; with two other weight files it is better on seven of the eight scenes and 0.008 mm worse on one
(bench/RESULTS.md).

Voxels are integrated a chunk at a time (every view per chunk, each step vectorised over the chunk), so the working
memory is set by the chunk, and the grid itself costs 8 bytes a voxel. The median holds every view's value of the
chunk, so it shrinks the chunk until views × voxels is at most :data:`MEDIAN_VALUES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from ramvsnet.inference.run_folder import MAX_SDF_MAGNITUDE, StageVolumes
from ramvsnet.meshing.voxel_grid import VoxelGrid

__all__ = ["Aggregate", "DistanceGrid", "integrate_distance_volumes", "median_of_observed"]

#: How a voxel's views are combined: their median (default) or their mean.
Aggregate = Literal["median", "mean"]


@dataclass(frozen=True)
class DistanceGrid:
    """grid: placement; distance: (X, Y, Z) float32 signed distance, the median (or mean) over the views that
    observed the voxel, scene units; weight: (X, Y, Z) float32 number of those views; truncation: the clip
    distance."""

    grid: VoxelGrid
    distance: np.ndarray
    weight: np.ndarray
    truncation: float


#: Voxels integrated at a time: each chunk's per-view projections take a few hundred bytes per voxel, so the
#: integration's working memory stays near 0.5 GB whatever the grid's size.
CHUNK_VOXELS = 1 << 20
#: The median's cap on views × voxels per chunk: each value, its observed flag, its sorted copy and the sort's
#: int64 index take 17 bytes, so about 0.3 GB.
MEDIAN_VALUES = 1 << 24


def median_of_observed(values: torch.Tensor, used: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per column, the median of ``values`` (V, n) over the rows where ``used`` (V, n) bool holds (the mean of the
    two middle values for an even count), and that count (n,) int64; columns with no row give 0."""
    count = used.sum(0)
    ordered = torch.sort(torch.where(used, values, torch.inf), dim=0).values  # the used values first, ascending
    k = count.clamp_min(1)
    low = ordered.gather(0, ((k - 1) // 2)[None])[0]
    high = ordered.gather(0, (k // 2)[None])[0]
    return torch.where(count > 0, (low + high) / 2, 0.0), count


def integrate_distance_volumes(volumes: list[StageVolumes], intrinsics: np.ndarray, extrinsics: np.ndarray,
                               grid: VoxelGrid, truncation: float, sdf_scale_planes: float = 10.0,
                               progress: bool = False, masks: np.ndarray | None = None,
                               chunk_voxels: int = CHUNK_VOXELS, aggregate: Aggregate = "median") -> DistanceGrid:
    """Integrate the views' distance volumes into ``grid``.

    Args:
        volumes: per view, its last-stage volumes: sdf (D, H, W) tanh range, hypotheses (D, H, W) increasing.
        intrinsics: (V, 3, 3) for the volumes' (H, W) grid; extrinsics: (V, 4, 4) world→camera.
        grid: the world voxel grid.
        truncation: distances are clipped to ±truncation (scene units); free space gets +truncation.
        sdf_scale_planes: τ in hypothesis spacings.
        progress: show a progress bar over voxel chunks.
        masks: optional (V, H, W) bool, the pixels each view may contribute; None = every pixel.
        chunk_voxels: voxels integrated at a time (every view per chunk); sets the working memory, not the result.
        aggregate: ``"median"`` or ``"mean"`` of the observing views' distances (the module's docstring).

    Returns:
        The :class:`DistanceGrid`.
    """
    for stage in volumes:
        if stage.sdf is None:
            raise ValueError("distance integration needs sdf volumes")
    if aggregate not in ("median", "mean"):
        raise ValueError(f"aggregate must be 'median' or 'mean', not {aggregate!r}")
    views = [_ViewColumns.of(stage, intrinsics[i], extrinsics[i], None if masks is None else masks[i])
             for i, stage in enumerate(volumes)]
    distance = np.empty(grid.count, np.float32)
    weight = np.empty(grid.count, np.float32)
    chunk = max(int(chunk_voxels), 1)
    if aggregate == "median":
        chunk = max(min(chunk, MEDIAN_VALUES // max(len(views), 1)), 1)
    starts = range(0, grid.count, chunk)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="integrate", unit="chunk")
    for start in starts:  # voxel chunks; within one, a loop over views, each step vectorised over the chunk
        stop = min(start + chunk, grid.count)
        centres = torch.from_numpy(grid.centres(start, stop))  # (n, 3) float64
        if aggregate == "median":
            values = torch.empty((len(views), len(centres)), dtype=torch.float32)
            observed = torch.empty((len(views), len(centres)), dtype=torch.bool)
            for row, view in enumerate(views):
                values[row], observed[row] = view.distances(centres, truncation, sdf_scale_planes)
            middle, count = median_of_observed(values, observed)
            del values, observed
            value = middle.double()
        else:
            total = torch.zeros(len(centres), dtype=torch.float64)
            count = torch.zeros(len(centres), dtype=torch.int64)
            for view in views:
                one, used = view.distances(centres, truncation, sdf_scale_planes)
                total += torch.where(used, one, 0.0)
                count += used
            value = total / count.clamp_min(1)
        distance[start:stop] = torch.where(count > 0, value, truncation).numpy()
        weight[start:stop] = count.numpy()
    return DistanceGrid(grid=grid, distance=distance.reshape(grid.shape), weight=weight.reshape(grid.shape),
                        truncation=float(truncation))


@dataclass(frozen=True)
class _ViewColumns:
    """One view's last-stage volumes as flat per-pixel columns, and its camera (torch tensors).

    sdf: (D, H·W) float32; first: (H·W,) float64 depth of plane 0; spacing: (H·W,) float64 plane spacing;
    allowed: (H·W,) bool or None; k: (3, 3); e: (4, 4) world→camera; height, width: the volumes' image size.
    """

    sdf: torch.Tensor
    first: torch.Tensor
    spacing: torch.Tensor
    allowed: torch.Tensor | None
    k: torch.Tensor
    e: torch.Tensor
    height: int
    width: int

    @staticmethod
    def of(stage: StageVolumes, intrinsics: np.ndarray, extrinsics: np.ndarray,
           mask: np.ndarray | None) -> _ViewColumns:
        sdf = torch.from_numpy(np.ascontiguousarray(stage.sdf, dtype=np.float32))
        hypo = torch.from_numpy(np.ascontiguousarray(stage.hypotheses[:2], dtype=np.float64))
        d, h, w = sdf.shape
        allowed = None if mask is None else torch.from_numpy(np.ascontiguousarray(mask, dtype=bool)).reshape(-1)
        return _ViewColumns(sdf=sdf.reshape(d, -1), first=hypo[0].reshape(-1),
                            spacing=(hypo[1] - hypo[0]).reshape(-1), allowed=allowed,
                            k=torch.from_numpy(np.asarray(intrinsics, np.float64)),
                            e=torch.from_numpy(np.asarray(extrinsics, np.float64)), height=h, width=w)

    def distances(self, centres: torch.Tensor, truncation: float,
                  sdf_scale_planes: float) -> tuple[torch.Tensor, torch.Tensor]:
        """This view's signed distance at ``centres`` (n, 3) world points (float64, scene units, clipped to
        ±truncation) and whether the view observes each (n,) bool; the rules are the module's."""
        d = self.sdf.shape[0]
        e, k, w, h = self.e, self.k, self.width, self.height
        cam = centres @ e[:3, :3].T + e[:3, 3]
        z = cam[:, 2]
        front = z > 1e-6
        pix = cam @ k.T
        safe = torch.where(front, pix[:, 2], 1.0)
        u = torch.round(pix[:, 0] / safe)
        v = torch.round(pix[:, 1] / safe)
        seen = front & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        index = torch.where(seen, v * w + u, 0).long()
        if self.allowed is not None:
            seen &= self.allowed[index]
        first = self.first[index]
        spacing = self.spacing[index].clamp_min(1e-12)
        t = (z - first) / spacing
        inside = seen & (t >= 0) & (t <= d - 1)
        free = seen & (t < 0)
        lo = t.clamp(0, d - 1).floor().clamp(max=d - 2).long()
        frac = (t.clamp(0, d - 1) - lo).clamp(0, 1)
        s_lo = self.sdf[lo, index].double()
        s_hi = self.sdf[lo + 1, index].double()
        s = (s_lo + frac * (s_hi - s_lo)).clamp(-MAX_SDF_MAGNITUDE, MAX_SDF_MAGNITUDE)
        dist = torch.atanh(s) * sdf_scale_planes * spacing  # at z, or at the window's nearer end outside it
        offset = (t - t.clamp(0, d - 1)) * spacing  # how far z lies beyond the window (< 0 in front of it)
        extended = dist - offset  # one unit of distance per unit of depth outside the window
        band = seen & (t > d - 1) & (dist < 0) & (extended > -truncation)  # behind the surface, within truncation
        value = torch.where(inside, dist, extended).clamp(-truncation, truncation)
        return value, inside | free | band
