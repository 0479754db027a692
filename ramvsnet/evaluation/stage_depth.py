"""Each cascade stage's own depth scored against GT: which stage loses the surface.

A run's depth map is the last stage's (θ-fused) depth. When it is wrong, the cause can lie at any stage: stage 1
may pick the wrong surface, or a later stage's window (its D planes around the previous stage's depth) may miss
GT, or the last stage may find the right surface but place it imprecisely. For runs with cached volumes
(``infer --save-volumes``) this scores, per stage s, the plain expectation Σ_i P_i d_i over the stage's planes at
the stage's own resolution (GT brought to the run's grid by :func:`ramvsnet.data.transforms.resize_nearest`, as
``eval`` brings it to a run's, then taken at the stage's own pixels by :mod:`ramvsnet.geometry.stage_grid`, as
training takes it), per region, and the share of GT depths that lie inside the stage's hypothesis window
[d_0, d_{D−1}]. A stage whose window misses GT cannot recover it; one whose window holds GT but whose expectation
is far off has matched badly.

How much of the *run's* error each stage's misses carry is the third figure: over the pixels the run's depth map
scores (GT and a prediction), the share of its summed relative error |d − d_gt| / d_gt that lies on pixels whose GT
is outside the stage's window (each run pixel tested against its nearest stage pixel's window), and the
AbsRel of those pixels. On the half-size motorcycle pair the shipped RA-MVSNet's stage 3 holds GT at 63 % of the
pixels, and the rest carry 92 % of the run's error: it is lost before the last stage refines, not by it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ramvsnet.data.scene_folder import SceneFolder
from ramvsnet.data.transforms import resize_nearest
from ramvsnet.errors import InputError
from ramvsnet.evaluation.run_depth import PooledDepths, RegionDepthMetrics, region_depth_metrics
from ramvsnet.geometry.stage_grid import from_stage_grid, stage_stride, to_stage_grid
from ramvsnet.inference.run_folder import RunFolder, StageVolumes
from ramvsnet.models.fusion import expected_depth

__all__ = ["StageDepthMetrics", "StageWindowMisses", "gt_outside_window", "stage_depth", "stage_depth_metrics",
           "stage_window_misses"]


@dataclass(frozen=True)
class StageDepthMetrics:
    """One stage's expectation depth against GT, pooled over the scored views.

    Attributes:
        stage: 1 (coarsest) to the number of stages.
        planes: the stage's hypothesis planes D.
        height, width: the stage's resolution, pixels.
        depth: depth metrics of the expectation, per region (``coverage`` is 1: every pixel has one).
        gt_in_window: share of GT pixels whose depth lies inside the stage's window [d_0, d_{D−1}].
        spacing_median: median plane spacing of the stage over its pixels, scene units.
        error_share_outside: share of the run's summed relative error (its depth map against GT at the run's
            resolution) on pixels whose GT lies outside this stage's window; None when the run's error is 0.
        abs_rel_outside: the run's AbsRel over those pixels; None when there are none (JSON null).
    """

    stage: int
    planes: int
    height: int
    width: int
    depth: RegionDepthMetrics
    gt_in_window: float
    spacing_median: float
    error_share_outside: float | None
    abs_rel_outside: float | None

    def as_dict(self) -> dict[str, Any]:
        return {"stage": self.stage, "planes": self.planes, "size": [self.height, self.width],
                "spacing_median": self.spacing_median, "gt_in_window": self.gt_in_window,
                "error_share_outside": self.error_share_outside, "abs_rel_outside": self.abs_rel_outside,
                "depth": self.depth.as_dict()}


def stage_depth(stage: StageVolumes) -> np.ndarray:
    """(H, W) float32 plain expectation Σ_i P_i d_i of one stage's volumes (prob and hypotheses (D, H, W)), P
    renormalised over the planes as the network's own expectation is (:func:`ramvsnet.models.fusion.expected_depth`;
    cached volumes may be float16)."""
    prob, hypotheses = (torch.from_numpy(np.asarray(a, dtype=np.float64))[None] for a in (stage.prob, stage.hypotheses))
    return expected_depth(prob, hypotheses)[0].numpy().astype(np.float32)


def gt_outside_window(gt: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(H, W) bool: GT depth known (finite, > 0) and outside the window [``low``, ``high``] (a stage's first and
    last hypothesis depths on the same grid, scene units)."""
    known = np.isfinite(gt) & (gt > 0)
    return known & ~((gt >= low) & (gt <= high))


@dataclass(frozen=True)
class StageWindowMisses:
    """Where one stage's window misses GT, in one view.

    Attributes:
        valid: (H_s, W_s) bool, GT known on the stage's grid.
        outside: (H_s, W_s) bool, GT known there and outside the stage's window [d_0, d_{D−1}].
        outside_at_run: (H, W) bool, the same test at the run's resolution: GT there against the window of the
            nearest stage pixel (:func:`ramvsnet.geometry.stage_grid.from_stage_grid`).
    """

    valid: np.ndarray
    outside: np.ndarray
    outside_at_run: np.ndarray


def stage_window_misses(gt_run: np.ndarray, hypotheses: np.ndarray) -> StageWindowMisses:
    """:class:`StageWindowMisses` of one stage (``hypotheses`` (D, H_s, W_s), scene units) against a view's GT depth
    on the run's grid ``gt_run`` (H, W) (0 or non-finite = none); the stage's GT is ``gt_run`` at the stage's own
    pixels (:func:`ramvsnet.geometry.stage_grid.to_stage_grid`)."""
    stride = stage_stride(gt_run.shape, hypotheses.shape)
    gt = to_stage_grid(gt_run, stride)
    low = np.ascontiguousarray(hypotheses[0], dtype=np.float32)
    high = np.ascontiguousarray(hypotheses[-1], dtype=np.float32)
    return StageWindowMisses(valid=np.isfinite(gt) & (gt > 0), outside=gt_outside_window(gt, low, high),
                             outside_at_run=gt_outside_window(gt_run, *(from_stage_grid(h, *gt_run.shape, stride)
                                                                         for h in (low, high))))


@dataclass
class _StagePool:
    """One stage's pixels over the views scored so far (lists of flat arrays)."""

    planes: int
    height: int
    width: int
    pred: list[np.ndarray] = field(default_factory=list)
    gt: list[np.ndarray] = field(default_factory=list)
    boundary: list[np.ndarray | None] = field(default_factory=list)
    textureless: list[np.ndarray | None] = field(default_factory=list)
    inside: list[np.ndarray] = field(default_factory=list)
    spacing: list[np.ndarray] = field(default_factory=list)
    run_outside: list[np.ndarray] = field(default_factory=list)


def stage_depth_metrics(pairs: Sequence[tuple[RunFolder, SceneFolder]]) -> tuple[StageDepthMetrics, ...] | None:
    """:class:`StageDepthMetrics` of every stage over every view of every (run, scene) pair that has GT depth and
    cached volumes; None when no view has both.

    Raises:
        InputError: an unreadable depth map, mask or volume file (from the readers), or views whose volumes hold
            different numbers of stages.
    """
    pools: list[_StagePool] | None = None
    run_errors: list[np.ndarray] = []  # the run's relative error at its scored pixels, per view (for every stage)
    for run, scene in pairs:
        for view_id in run.info().view_ids:
            view = scene.views.get(view_id)
            if view is None or not run.volumes_path(view_id).is_file():
                continue
            gt_full = view.load_depth()
            if gt_full is None:
                continue
            stages = run.read_volumes(view_id)
            if pools is None:
                pools = [_StagePool(*s.prob.shape) for s in stages]
            if len(stages) != len(pools):
                raise InputError(run.volumes_path(view_id), "stages",
                                 f"holds {len(stages)} stages where the run's other views hold {len(pools)}")
            final = run.read_depth(view_id)
            boundary, textureless = (resize_nearest(mask, *final.shape)
                                     for mask in (view.load_boundary(), view.load_textureless()))
            gt_run = resize_nearest(gt_full, *final.shape)
            scored = np.isfinite(gt_run) & (gt_run > 0) & (final > 0)
            run_errors.append(np.abs(final - gt_run)[scored] / gt_run[scored])
            for pool, stage in zip(pools, stages):
                height, width = stage.prob.shape[1:]
                stride = stage_stride(final.shape, (height, width))
                gt = to_stage_grid(gt_run, stride)
                hypotheses = np.asarray(stage.hypotheses, dtype=np.float64)
                pool.pred.append(stage_depth(stage).ravel())
                pool.gt.append(gt.ravel())
                misses = stage_window_misses(gt_run, hypotheses)
                pool.inside.append(~misses.outside[misses.valid])
                pool.run_outside.append(misses.outside_at_run[scored])
                pool.spacing.append((hypotheses[1] - hypotheses[0]).ravel() if len(hypotheses) > 1
                                    else np.zeros(height * width))
                for masks, mask in ((pool.boundary, boundary), (pool.textureless, textureless)):
                    masks.append(None if mask is None else to_stage_grid(mask, stride).ravel())
    if pools is None:
        return None
    out = []
    run_error = np.concatenate(run_errors)
    total = float(run_error.sum())
    for index, pool in enumerate(pools, start=1):
        pooled = PooledDepths.join(pool.pred, pool.gt, pool.boundary, pool.textureless)
        inside = np.concatenate(pool.inside)
        outside = np.concatenate(pool.run_outside)
        out.append(StageDepthMetrics(stage=index, planes=pool.planes, height=pool.height, width=pool.width,
                                     depth=region_depth_metrics(pooled),
                                     gt_in_window=float(inside.mean()) if inside.size else float("nan"),
                                     spacing_median=float(np.median(np.concatenate(pool.spacing))),
                                     error_share_outside=float(run_error[outside].sum()) / total if total > 0
                                     else None,
                                     abs_rel_outside=float(run_error[outside].mean()) if outside.any()
                                     else None))
    return tuple(out)
