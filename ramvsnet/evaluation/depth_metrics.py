"""Depth-map metrics over valid GT pixels: AbsRel, MAE, fractions within absolute and relative tolerances."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DepthMetrics", "depth_metrics"]


@dataclass(frozen=True)
class DepthMetrics:
    """pixels: valid GT pixels counted; abs_rel: mean |p − g| / g; mae: mean |p − g| (scene units); median_ae: median
    |p − g| (scene units);
    within_1/2/4: fraction with |p − g| < 1, 2, 4 scene units; within_1pct/2pct: |p − g| / g < 1 %, 2 %;
    coverage: fraction of the valid GT pixels that have a prediction (p > 0; < 1 where θ-fusion dropped pixels)."""

    pixels: int
    abs_rel: float
    mae: float
    median_ae: float
    within_1: float
    within_2: float
    within_4: float
    within_1pct: float
    within_2pct: float
    coverage: float = 1.0


def depth_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None,
                  predicted_only: bool = False) -> DepthMetrics:
    """Metrics of (…) predicted depth against (…) GT depth over pixels with GT > 0 (finite) and ``mask``.

    With ``predicted_only`` the error metrics count only pixels that have a prediction (p > 0), as for filtered depth
    maps; otherwise a missing prediction counts as an error of g. ``coverage`` is reported either way.
    Returns NaN metrics (pixels = 0) when no pixel qualifies.
    """
    valid = np.isfinite(gt) & (gt > 0) & np.isfinite(pred)
    if mask is not None:
        valid &= mask
    total = int(valid.sum())
    coverage = float((pred[valid] > 0).mean()) if total else float("nan")
    if predicted_only:
        valid &= pred > 0
    n = int(valid.sum())
    if n == 0:
        nan = float("nan")
        return DepthMetrics(0, nan, nan, nan, nan, nan, nan, nan, nan, coverage)
    err = np.abs(pred[valid].astype(np.float64) - gt[valid])
    rel = err / gt[valid]
    return DepthMetrics(pixels=n, abs_rel=float(rel.mean()), mae=float(err.mean()), median_ae=float(np.median(err)),
                        within_1=float((err < 1).mean()), within_2=float((err < 2).mean()),
                        within_4=float((err < 4).mean()), within_1pct=float((rel < 0.01).mean()),
                        within_2pct=float((rel < 0.02).mean()), coverage=coverage)
