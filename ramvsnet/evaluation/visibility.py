"""Depth error by how many of its source views see each pixel's GT surface point: occlusion as a cause of error.

A cost volume compares the reference pixel's features with the source views' features at each hypothesis. Where
the GT point is hidden from a source view by something in front of it, that view's features at the true depth
belong to the occluder, and the match cost there is wrong. CasMVSNet's variance averages such views in; RA-MVSNet's
adaptive view weights (eq. 3) are meant to turn them down. This splits a run's depth error by k, the number of the
reference view's source views (the first N − 1 of its pair list, as ``infer`` used them) that see the pixel's GT
point, and pools the pixels hidden from at least one of them ("occluded") against the rest.

A source view **sees** a reference pixel's GT point X (the pixel's ray at its GT depth) when X projects inside the
source image, in front of the camera, and the source's own GT depth at the nearest pixel is valid and at least
z · (1 − ``tolerance``), z the depth of X in the source: no GT surface lies in front of X along that source's ray.
It is **hidden** (occluded) when X projects inside the image but the source's GT surface there is nearer than
z · (1 − tolerance); outside the image (or behind the camera) it is neither: the warping masks such samples, so
they are a missing view, not a wrong one. tolerance = 1 % by default: far below an occluder's depth step at an
object's edge in the scenes this is for (DTU-scale objects 5–10 cm above a table at 0.5–0.9 m), far above the
nearest-pixel error on a slanted surface.

Reference views whose sources lack GT depth are left out (a real stereo pair with one GT map has no visibility).
Computed at the scene's resolution, then brought to the prediction's grid by the same nearest resize as the GT
depth (:mod:`ramvsnet.evaluation.run_depth`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ramvsnet.data.scene_folder import SceneFolder
from ramvsnet.data.transforms import resize_nearest
from ramvsnet.evaluation.depth_metrics import DepthMetrics, depth_metrics
from ramvsnet.inference.run_folder import RunFolder

__all__ = ["DEFAULT_TOLERANCE", "SourceVisibility", "VisibilityDepthMetrics", "scene_depth",
           "scene_view_visibility", "source_visibility", "visibility_depth_metrics"]

#: Relative depth margin of the visibility test (module docstring).
DEFAULT_TOLERANCE = 0.01


@dataclass(frozen=True)
class SourceVisibility:
    """Per reference pixel, what its source views see of its GT point.

    Attributes:
        seen: (H, W) int16, the number of source views that see the point; −1 where the reference has no GT.
        hidden: (H, W) int16, the number of source views in whose image the point lies but behind their GT surface.
    """

    seen: np.ndarray
    hidden: np.ndarray


def source_visibility(ref_depth: np.ndarray, ref_intrinsic: np.ndarray, ref_extrinsic: np.ndarray,
                      sources: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
                      tolerance: float = DEFAULT_TOLERANCE) -> SourceVisibility:
    """Which source views see each reference pixel's GT point (module docstring).

    Args:
        ref_depth: (H, W) reference GT depth, scene units; 0 or non-finite = none.
        ref_intrinsic: 3×3 for that grid (pixel centres at integer coordinates); ref_extrinsic: 4×4 world→camera.
        sources: per source view (GT depth (h, w), intrinsic 3×3 for it, extrinsic 4×4 world→camera).
        tolerance: relative depth margin, ≥ 0.

    Returns:
        The counts of seeing and hiding sources per reference pixel.
    """
    height, width = ref_depth.shape
    valid = np.isfinite(ref_depth) & (ref_depth > 0)
    seen = np.zeros((height, width), dtype=np.int16)
    hidden = np.zeros((height, width), dtype=np.int16)
    # reference camera coordinates of every pixel at its GT depth, one float32 plane per axis (1e-7 relative)
    z = np.where(valid, ref_depth, 0).astype(np.float32)
    v_grid, u_grid = np.mgrid[0:height, 0:width].astype(np.float32)
    k_inv = np.linalg.inv(np.asarray(ref_intrinsic, dtype=np.float64)).astype(np.float32)
    cam = [(k_inv[i, 0] * u_grid + k_inv[i, 1] * v_grid + k_inv[i, 2]) * z for i in range(3)]
    e_ref = np.asarray(ref_extrinsic, dtype=np.float64)
    for src_depth, src_intrinsic, src_extrinsic in sources:
        # reference camera → source pixels in one affine map: K_s (R_s R_0ᵀ (x − t_0) + t_s)
        e_src = np.asarray(src_extrinsic, dtype=np.float64)
        k_src = np.asarray(src_intrinsic, dtype=np.float64)
        rotation = e_src[:3, :3] @ e_ref[:3, :3].T
        matrix = (k_src @ rotation).astype(np.float32)
        offset = (k_src @ (e_src[:3, 3] - rotation @ e_ref[:3, 3])).astype(np.float32)
        zu, zv, zs = (matrix[i, 0] * cam[0] + matrix[i, 1] * cam[1] + matrix[i, 2] * cam[2] + offset[i]
                      for i in range(3))  # K's last row is (0, 0, 1): zs is the depth in the source
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = zu / zs, zv / zs
        h_src, w_src = src_depth.shape
        inside = valid & (zs > 0) & (u > -0.5) & (u < w_src - 0.5) & (v > -0.5) & (v < h_src - 0.5)
        col = np.rint(np.where(inside, u, 0)).astype(np.intp).clip(0, w_src - 1)
        row = np.rint(np.where(inside, v, 0)).astype(np.intp).clip(0, h_src - 1)
        surface = np.asarray(src_depth, dtype=np.float32)[row, col]
        known = inside & np.isfinite(surface) & (surface > 0)
        in_front = surface < zs * np.float32(1.0 - tolerance)
        seen += known & ~in_front
        hidden += known & in_front
    seen[~valid] = -1
    return SourceVisibility(seen=seen, hidden=hidden)


def scene_depth(scene: SceneFolder, view_id: int) -> np.ndarray | None:
    """The GT depth of one view of ``scene`` (None where the view or its GT is missing)."""
    return scene.views[view_id].load_depth() if view_id in scene.views else None


def scene_view_visibility(scene: SceneFolder, view_id: int, num_views: int,
                          depth_of: Callable[[int], np.ndarray | None] | None = None,
                          tolerance: float = DEFAULT_TOLERANCE) -> tuple[SourceVisibility | None, int]:
    """:func:`source_visibility` of one reference view of ``scene`` against the source views a run of
    ``num_views`` views used (the first N − 1 of its pair list), at the scene's resolution, and how many sources;
    (None, 0) unless the view and each of those sources have GT depth.

    ``depth_of(view_id)`` gives a view's GT depth (None: none); default: the scene's own, read from disk.
    """
    if depth_of is None:
        depth_of = functools.partial(scene_depth, scene)
    source_ids = [src for src, _ in scene.pairs.get(view_id, [])][: max(0, num_views - 1)]
    ref_depth = depth_of(view_id) if source_ids else None
    if ref_depth is None:
        return None, 0
    sources = []
    for src in source_ids:
        src_depth = depth_of(src)
        if src_depth is None:
            return None, 0
        sources.append((src_depth, scene.views[src].cam.intrinsic, scene.views[src].cam.extrinsic))
    cam = scene.views[view_id].cam
    return source_visibility(ref_depth, cam.intrinsic, cam.extrinsic, sources, tolerance), len(sources)


@dataclass(frozen=True)
class VisibilityDepthMetrics:
    """A run's depth error split by source visibility, pooled over the scored views.

    Attributes:
        sources: N − 1, the most source views a reference used.
        tolerance: the test's relative depth margin.
        views: the reference views scored (those whose sources all have GT depth).
        seen_by: index k: the pixels that k source views see (NaN metrics where none; :meth:`as_dict` leaves those
            out).
        seen_share: index k: their share of the scored pixels.
        occluded: the pixels hidden from at least one source view; unoccluded: the others.
        occluded_share: the share of the scored pixels that are occluded.
    """

    sources: int
    tolerance: float
    views: int
    seen_by: tuple[DepthMetrics, ...]
    seen_share: tuple[float, ...]
    occluded: DepthMetrics
    unoccluded: DepthMetrics
    occluded_share: float

    def as_dict(self) -> dict[str, Any]:
        return {"sources": self.sources, "tolerance": self.tolerance, "views": self.views,
                "occluded_share": self.occluded_share, "occluded": asdict(self.occluded),
                "unoccluded": asdict(self.unoccluded),
                "seen_by": [{"sources_seeing": k, "share": share, **asdict(metrics)}
                            for k, (metrics, share) in enumerate(zip(self.seen_by, self.seen_share))
                            if metrics.pixels]}  # counts no pixel has are left out (their means are undefined)


def visibility_depth_metrics(pairs: Sequence[tuple[RunFolder, SceneFolder]],
                             tolerance: float = DEFAULT_TOLERANCE) -> VisibilityDepthMetrics | None:
    """:class:`VisibilityDepthMetrics` of every (run, scene) pair's views whose GT and sources' GT exist; None when
    no view qualifies.

    Raises:
        InputError: an unreadable depth map (from the readers).
    """
    preds, gts, seen_maps, hidden_maps = [], [], [], []
    most_sources = 0
    for run, scene in pairs:
        info = run.info()
        gt_of = functools.cache(functools.partial(scene_depth, scene))  # a view is a source of several references
        for view_id in info.view_ids:
            vis, num_sources = scene_view_visibility(scene, view_id, info.num_views, gt_of, tolerance)
            if vis is None:
                continue
            ref_gt = gt_of(view_id)
            pred = run.read_depth(view_id)
            height, width = pred.shape
            preds.append(pred.ravel())
            gts.append(resize_nearest(ref_gt, height, width).ravel())
            seen_maps.append(resize_nearest(vis.seen, height, width).ravel())
            hidden_maps.append(resize_nearest(vis.hidden, height, width).ravel())
            most_sources = max(most_sources, num_sources)
    if not preds:
        return None
    pred, gt = np.concatenate(preds), np.concatenate(gts)
    seen, hidden = np.concatenate(seen_maps), np.concatenate(hidden_maps)
    scored = (seen >= 0) & np.isfinite(gt) & (gt > 0)
    total = max(1, int(scored.sum()))
    seen_by = tuple(depth_metrics(pred, gt, scored & (seen == k)) for k in range(most_sources + 1))
    shares = tuple(float((scored & (seen == k)).sum()) / total for k in range(most_sources + 1))
    occluded = scored & (hidden > 0)
    return VisibilityDepthMetrics(sources=most_sources, tolerance=float(tolerance), views=len(preds), seen_by=seen_by,
                                  seen_share=shares, occluded=depth_metrics(pred, gt, occluded),
                                  unoccluded=depth_metrics(pred, gt, scored & ~occluded),
                                  occluded_share=float(occluded.sum()) / total)
