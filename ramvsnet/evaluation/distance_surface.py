"""Where the distance branch alone puts the surface: the depth at which the last stage's S crosses zero, scored
against GT like a depth map.

The θ-fused depth map mixes both branches (P weights the planes, S only selects them). The SDF mesh
(``ramvsnet mesh``) integrates S by itself, so how well S locates the surface on its own decides how good that
mesh can be. Along a pixel's ray the hypotheses d_0 < … < d_{D−1} carry S_i = tanh(dist_i / τ), dist > 0 in front
of the surface (docs/ARCHITECTURE.md). The surface is at the first i with S_i > 0 ≥ S_{i+1}; between the two planes
the distance is taken as linear in depth (a plane surface seen along the ray), i.e. linear in τ · atanh(S), so

    d = d_i + (d_{i+1} − d_i) · a_i / (a_i − a_{i+1}),   a = atanh(S)   (τ cancels).

Pixels whose S never goes from positive to non-positive inside the window have no crossing (depth 0): they count
as missed (``coverage`` below 1), as θ-fusion's dropped pixels do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ramvsnet.data.scene_folder import SceneFolder
from ramvsnet.evaluation.run_depth import RegionDepthMetrics, pooled_depths, region_depth_metrics
from ramvsnet.inference.run_folder import MAX_SDF_MAGNITUDE, RunFolder

__all__ = ["DistanceSurfaceMetrics", "distance_surface_metrics", "distance_zero_depth"]


def distance_zero_depth(sdf: np.ndarray, hypotheses: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth of the first + → − zero crossing of S along each pixel's hypotheses; 0 where none.

    Args:
        sdf: (D, H, W) predicted S in (−1, 1), positive in front of the surface.
        hypotheses: (D, H, W) hypothesis depths, increasing along D, scene units.
    """
    s = np.clip(np.asarray(sdf, dtype=np.float64), -MAX_SDF_MAGNITUDE, MAX_SDF_MAGNITUDE)
    hypo = np.asarray(hypotheses, dtype=np.float64)
    if s.shape != hypo.shape or s.ndim != 3:
        raise ValueError(f"sdf {s.shape} and hypotheses {hypo.shape} must both be (D, H, W)")
    if s.shape[0] < 2:
        return np.zeros(s.shape[1:], np.float32)
    crosses = (s[:-1] > 0) & (s[1:] <= 0)  # (D − 1, H, W)
    found = crosses.any(axis=0)
    first = np.argmax(crosses, axis=0)[None]  # (1, H, W)
    a0 = np.arctanh(np.take_along_axis(s, first, 0)[0])
    a1 = np.arctanh(np.take_along_axis(s, first + 1, 0)[0])
    d0 = np.take_along_axis(hypo, first, 0)[0]
    d1 = np.take_along_axis(hypo, first + 1, 0)[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(found, a0 / (a0 - a1), 0.0)  # a0 > 0 ≥ a1 where found, so t ∈ (0, 1]
    return np.where(found, d0 + t * (d1 - d0), 0.0).astype(np.float32)


@dataclass(frozen=True)
class DistanceSurfaceMetrics:
    """The zero-crossing depth of S scored against GT.

    Attributes:
        depth: its depth metrics pooled over the views with GT and volumes, per region; ``coverage`` is the share
            of GT pixels whose S crosses zero inside the hypothesis window.
        signed_median: median of (crossing depth − GT depth), scene units (< 0: S puts the surface in front of the
            GT one), over the pixels with GT, a crossing and a θ-fused depth;
        median_ae: median |crossing depth − GT depth| over those pixels, scene units;
        fused_median_ae: the run's θ-fused depth maps' median absolute error over the same pixels, for comparison.
        views: how many views were scored (those with GT and an ``sdf`` volume).
    """

    depth: RegionDepthMetrics
    signed_median: float
    median_ae: float
    fused_median_ae: float
    views: int

    def as_dict(self) -> dict[str, Any]:
        return {"depth": self.depth.as_dict(), "signed_median": self.signed_median, "median_ae": self.median_ae,
                "fused_median_ae": self.fused_median_ae, "views": self.views}


def distance_surface_metrics(pairs: Sequence[tuple[RunFolder, SceneFolder]]) -> DistanceSurfaceMetrics | None:
    """:class:`DistanceSurfaceMetrics` over every view of every (run, scene) pair that has GT depth and a cached
    ``sdf`` volume (``infer --save-volumes`` of a ramvsnet run); None when no view has both.

    Raises:
        InputError: an unreadable depth map, mask or volume file (from the readers).
    """
    fused: list[np.ndarray] = []  # the run's depth maps of the scored views, in pooling order

    def crossing(run: RunFolder, view_id: int) -> np.ndarray | None:
        if not run.volumes_path(view_id).is_file():
            return None
        last = run.read_volumes(view_id, last_only=True, probabilities=False)[0]  # S and its planes alone
        if last.sdf is None:
            return None
        fused.append(run.read_depth(view_id).ravel())
        return distance_zero_depth(last.sdf, last.hypotheses)

    pooled = pooled_depths(pairs, depth_of=crossing)
    if pooled is None:
        return None
    fused_pred = np.concatenate(fused)
    both = np.isfinite(pooled.gt) & (pooled.gt > 0) & (pooled.pred > 0) & (fused_pred > 0)
    gt = pooled.gt[both].astype(np.float64)
    error = pooled.pred[both] - gt
    fused_error = fused_pred[both] - gt
    nan = math.nan
    return DistanceSurfaceMetrics(depth=region_depth_metrics(pooled),
                                  signed_median=float(np.median(error)) if both.any() else nan,
                                  median_ae=float(np.median(np.abs(error))) if both.any() else nan,
                                  fused_median_ae=float(np.median(np.abs(fused_error))) if both.any() else nan,
                                  views=len(fused))
