"""Depth-map fusion: photometric mask, geometric (static or dynamic) consistency, averaging, back-projection.

For each reference view: keep pixels with confidence ≥ ``min_confidence`` and depth > 0, reproject them through the
best ``num_sources`` source views (:mod:`ramvsnet.pointcloud.consistency`), apply the consistency levels
(:mod:`ramvsnet.pointcloud.levels`), and back-project the averaged depth of the kept pixels to world points coloured
by the reference image.

Two paths give the same cloud: on the CPU, where the C kernel is built, :mod:`ramvsnet.pointcloud.native_fusion`
(one C loop per view, views in parallel, no torch import); otherwise, and on CUDA, the torch path here (a loop over
views, each step batched over all pixels and sources). torch is imported only when the torch path runs.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ramvsnet.pointcloud.levels import ConsistencyLevel, dynamic_levels, static_levels
from ramvsnet.pointcloud.run_views import RunViews

if TYPE_CHECKING:
    import torch

_log = logging.getLogger(__name__)

#: reference view index → (its source view indices, best first; the consistency levels that can hold with them)
ViewJobs = dict[int, tuple[list[int], tuple[ConsistencyLevel, ...]]]

__all__ = ["FusedCloud", "FusionConfig", "check_view", "fuse_views"]


@dataclass(frozen=True)
class FusionConfig:
    """Thresholds of depth-map fusion.

    Attributes:
        min_confidence: photometric mask, keep confidence ≥ this (0 keeps all).
        num_sources: use at most this many source views per reference (pair.txt order).
        dynamic: D2HC-RMVSNet dynamic levels instead of one static level.
        min_views, max_reproj_px, max_rel_depth: the static level (issue: 1 px, 0.01, n views).
        levels: explicit levels (tight to loose), overriding both of the above when given.
    """

    min_confidence: float = 0.5
    num_sources: int = 10
    dynamic: bool = False
    min_views: int = 3
    max_reproj_px: float = 1.0
    max_rel_depth: float = 0.01
    levels: tuple[ConsistencyLevel, ...] | None = None

    def resolved_levels(self) -> tuple[ConsistencyLevel, ...]:
        if self.levels is not None:
            return self.levels
        if self.dynamic:
            return dynamic_levels()
        return static_levels(self.min_views, self.max_reproj_px, self.max_rel_depth)


@dataclass(frozen=True)
class FusedCloud:
    """The fused point cloud and the per-view masks and depths that made it.

    Attributes:
        points: (N, 3) float32 world points, scene units.
        colors: (N, 3) uint8 RGB.
        view_index: (N,) int64 index (into RunViews.view_ids) of the reference view of each point.
        masks: (V, H, W) bool kept pixels per view.
        depths: (V, H, W) float32 fused (averaged) depth per view, 0 where not kept.
    """

    points: np.ndarray
    colors: np.ndarray
    view_index: np.ndarray
    masks: np.ndarray
    depths: np.ndarray


def _usable_levels(levels: tuple[ConsistencyLevel, ...], num_sources: int) -> tuple[ConsistencyLevel, ...]:
    """The levels whose view count can hold with ``num_sources`` sources."""
    return tuple(lvl for lvl in levels if lvl.min_views <= num_sources)


def check_view(depth: torch.Tensor, confidence: torch.Tensor, intrinsic: torch.Tensor, extrinsic: torch.Tensor,
               padded_sources: torch.Tensor, source_intrinsics: torch.Tensor, source_extrinsics: torch.Tensor,
               levels: tuple[ConsistencyLevel, ...], min_confidence: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The photometric filter and the geometric check of one reference view against its sources.

    Args:
        depth, confidence: (H, W) reference depth (scene units, 0 = none) and confidence.
        intrinsic, extrinsic: (3, 3) K and (4, 4) world→camera of the reference view.
        padded_sources: (S, H + 2, W + 2) source depths (:func:`pad_source_depths`); source_intrinsics (S, 3, 3);
            source_extrinsics (S, 4, 4).
        levels: consistency levels, tight to loose (:func:`apply_levels`).
        min_confidence: pixels below it are not checked.

    Returns:
        (H, W) bool kept pixels and (H, W) float32 averaged depth of the kept pixels (0 elsewhere).
    """
    import torch

    from ramvsnet.pointcloud.consistency import reproject_through_sources
    from ramvsnet.pointcloud.levels import apply_levels

    photometric = (confidence >= min_confidence) & (depth > 0)
    pixels = torch.nonzero(photometric.reshape(-1))[:, 0]
    mask = torch.zeros(depth.numel(), dtype=torch.bool, device=depth.device)
    fused = torch.zeros(depth.numel(), dtype=torch.float32, device=depth.device)
    if pixels.numel():
        reprojection = reproject_through_sources(depth, intrinsic, extrinsic, padded_sources, source_intrinsics,
                                                 source_extrinsics, pixels)
        result = apply_levels(depth.reshape(-1)[pixels], reprojection, levels)
        mask[pixels] = result.mask
        fused[pixels] = result.depth.to(fused.dtype)
    return mask.reshape(depth.shape), fused.reshape(depth.shape)


def fuse_views(views: RunViews, config: FusionConfig = FusionConfig(), device: str | torch.device = "cpu",
               progress: bool = False, native: bool | None = None) -> FusedCloud:
    """Fuse all depth maps of a run into one point cloud.

    Args:
        views: the run's views (:func:`ramvsnet.pointcloud.run_views.load_run_views`).
        config: thresholds.
        device: torch device for the torch path.
        progress: show a progress bar over views.
        native: True for the C kernel (:mod:`ramvsnet.pointcloud.native_fusion`; RuntimeError when not built),
            False for the torch path, None (default) for the C kernel when it is built and ``device`` is the CPU.

    Returns:
        The :class:`FusedCloud`. Views whose levels cannot hold (fewer sources than any level's ``min_views``)
        contribute nothing and are named in a warning.
    """
    from ramvsnet.pointcloud import native_fusion

    levels = config.resolved_levels()
    v = views.depths.shape[0]
    jobs: ViewJobs = {}
    skipped: list[int] = []
    partial: list[int] = []
    for ref in range(v):
        sources = list(views.sources[ref][: config.num_sources])
        usable = _usable_levels(levels, len(sources))
        if usable and len(usable) < len(levels):
            partial.append(views.view_ids[ref])
        if not usable:
            skipped.append(views.view_ids[ref])
            continue
        jobs[ref] = (sources, usable)
    if skipped:
        _log.warning(f"views {skipped} have too few source views for any consistency level "
                     f"(need ≥ {min(lvl.min_views for lvl in levels)}); they contribute no points")
    if partial:
        _log.warning(f"views {partial} have fewer than {max(lvl.min_views for lvl in levels)} source views; "
                     "the levels needing more can never hold there and were skipped")
    if native is None:
        native = native_fusion.available() and str(device) == "cpu"
    if native:
        return native_fusion.fuse_native(views, jobs, config.min_confidence, progress)
    return _fuse_torch(views, jobs, config.min_confidence, device, progress)


def _fuse_torch(views: RunViews, jobs: ViewJobs, min_confidence: float, device: str | torch.device,
                progress: bool) -> FusedCloud:
    """The torch path of :func:`fuse_views`."""
    import torch

    from ramvsnet.geometry.projection import depth_to_world
    from ramvsnet.pointcloud.consistency import pad_source_depths

    v, h, w = views.depths.shape
    depths = torch.from_numpy(views.depths).to(device)
    confs = torch.from_numpy(views.confidences).to(device)
    ks = torch.from_numpy(views.intrinsics).to(device)
    es = torch.from_numpy(views.extrinsics).to(device)
    padded = pad_source_depths(depths)
    masks = torch.zeros((v, h, w), dtype=torch.bool, device=device)
    fused = torch.zeros((v, h, w), dtype=torch.float32, device=device)
    order = sorted(jobs)
    if progress:
        from tqdm import tqdm

        order = tqdm(order, desc="fuse", unit="view")
    for ref in order:  # loop over reference views; everything inside is batched over pixels and sources
        sources, usable = jobs[ref]
        masks[ref], fused[ref] = check_view(depths[ref], confs[ref], ks[ref], es[ref], padded[sources], ks[sources],
                                            es[sources], usable, min_confidence)
    world = depth_to_world(fused, ks, es)  # (V, H, W, 3)
    flat_mask = masks.reshape(v, -1).cpu().numpy()
    return FusedCloud(points=world[masks].cpu().numpy().astype(np.float32),
                      colors=views.images.reshape(v, -1, 3)[flat_mask],
                      view_index=np.nonzero(flat_mask)[0].astype(np.int64), masks=masks.cpu().numpy(),
                      depths=fused.cpu().numpy())
