"""Depth metrics of whole runs against their scenes' GT, pooled over views, overall and per region.

A run made with ``infer --max-size`` holds depth maps smaller than the scene's GT; the GT depth and the region masks
are then brought to the prediction's grid by nearest-neighbour resizing under the half-pixel convention (the same
mapping ``infer`` used for the intrinsics, :func:`ramvsnet.data.transforms.resize_nearest`), so no GT depth is ever
blended across an edge. Views without GT are left out.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from ramvsnet.data.scene_folder import SceneFolder
from ramvsnet.data.transforms import resize_nearest
from ramvsnet.evaluation.depth_metrics import DepthMetrics, depth_metrics
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.regions import PRECEDENCE, exclusive_masks

__all__ = ["REGIONS", "PooledDepths", "RegionDepthMetrics", "pooled_depths", "region_depth_metrics",
           "run_depth_metrics"]

#: The regions reported besides "all", in the vocabulary's precedence order (:mod:`ramvsnet.regions`): GT boundary,
#: textureless without boundary (boundary wins where the masks overlap), and the rest.
REGIONS = tuple(region.name for region in PRECEDENCE)


@dataclass(frozen=True)
class RegionDepthMetrics:
    """Pooled depth metrics: over every GT pixel, and per region of :mod:`ramvsnet.regions` (None where a view
    lacks region masks)."""

    all: DepthMetrics
    boundary: DepthMetrics | None
    textureless: DepthMetrics | None
    other: DepthMetrics | None

    def as_dict(self) -> dict[str, dict[str, float]]:
        """{"all": {...}, "boundary": {...}, ...}, regions without masks left out."""
        out = {"all": asdict(self.all)}
        for name in REGIONS:
            value = getattr(self, name)
            if value is not None:
                out[name] = asdict(value)
        return out


@dataclass(frozen=True)
class PooledDepths:
    """Predicted and GT depth of every scored pixel, flattened and concatenated over views (at the prediction's
    grid), with the region masks (None where a view lacks them)."""

    pred: np.ndarray
    gt: np.ndarray
    boundary: np.ndarray | None
    textureless: np.ndarray | None

    @staticmethod
    def join(preds: list[np.ndarray], gts: list[np.ndarray], boundaries: list[np.ndarray | None],
             textureless: list[np.ndarray | None]) -> PooledDepths:
        """The views' flat arrays concatenated; the region masks only where every view has both (else None)."""
        whole = not any(m is None for m in boundaries + textureless)
        return PooledDepths(np.concatenate(preds), np.concatenate(gts),
                            np.concatenate(boundaries) if whole else None,  # type: ignore[arg-type]
                            np.concatenate(textureless) if whole else None)  # type: ignore[arg-type]


def pooled_depths(pairs: Sequence[tuple[RunFolder, SceneFolder]], views: Sequence[int] | None = None,
                  depth_of: Callable[[RunFolder, int], np.ndarray | None] | None = None) -> PooledDepths | None:
    """The pixels :func:`run_depth_metrics` scores; None when no view has GT.

    ``depth_of(run, view_id)`` gives the (H, W) depth to score (0 = no prediction), or None to leave the view out;
    default: the run's depth map. ``views`` as in :func:`run_depth_metrics`.
    """
    preds, gts = [], []
    boundaries: list[np.ndarray | None] = []
    textureless: list[np.ndarray | None] = []
    for run, scene in pairs:
        for view_id in run.info().view_ids:
            if views is not None and view_id not in views:
                continue
            view = scene.views.get(view_id)
            gt = None if view is None else view.load_depth()
            if gt is None:
                continue
            pred = run.read_depth(view_id) if depth_of is None else depth_of(run, view_id)
            if pred is None:
                continue
            height, width = pred.shape
            preds.append(pred.ravel())
            gts.append(resize_nearest(gt, height, width).ravel())
            for masks, loader in ((boundaries, view.load_boundary), (textureless, view.load_textureless)):
                mask = loader()
                masks.append(None if mask is None else resize_nearest(mask, height, width).ravel())
    if not preds:
        return None
    return PooledDepths.join(preds, gts, boundaries, textureless)


def region_depth_metrics(pooled: PooledDepths, predicted_only: bool = False) -> RegionDepthMetrics:
    """:func:`depth_metrics` of ``pooled`` over every pixel and per region (regions None without masks)."""
    overall = depth_metrics(pooled.pred, pooled.gt, predicted_only=predicted_only)
    if pooled.boundary is None or pooled.textureless is None:
        return RegionDepthMetrics(overall, None, None, None)
    masks = exclusive_masks(pooled.textureless, pooled.boundary)
    return RegionDepthMetrics(overall, **{name: depth_metrics(pooled.pred, pooled.gt, masks[name], predicted_only)
                                          for name in REGIONS})


def run_depth_metrics(pairs: Sequence[tuple[RunFolder, SceneFolder]],
                      views: Sequence[int] | None = None, predicted_only: bool = False) -> RegionDepthMetrics | None:
    """Metrics pooled over every view with GT of every (run, scene) pair; None when no view has GT.

    ``views`` restricts the pooling to these view ids (of every pair); None = all of each run's views.
    ``predicted_only``: errors over the pixels with a prediction only (:func:`depth_metrics`).

    Raises:
        InputError: an unreadable depth map or mask (from the readers).
    """
    pooled = pooled_depths(pairs, views)
    return None if pooled is None else region_depth_metrics(pooled, predicted_only)
