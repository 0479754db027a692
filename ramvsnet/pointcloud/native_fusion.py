"""Depth-map fusion on the CPU without torch: the consistency check in C, the rest in numpy.

:func:`fuse_masks_native` and :func:`world_points` give what the torch path of
:func:`ramvsnet.pointcloud.fusion.fuse_views` gives (the same masks up to pixels whose round trip lands within float
rounding of a threshold, tested) for a fraction of the time and without importing torch, which alone was about half
of what ``ramvsnet fuse`` took:

- the per-pixel work, the photometric filter, the round trip through every source and the consistency levels, is
  one C loop per reference view (``ramvsnet/pointcloud/_consistency.c``, built by the normal install), in float64,
  with no (sources × pixels) intermediate;
- the camera algebra (two 3×3 matrices and two offsets per source) is folded here in float64, once per view;
- views run in parallel threads (the C loop releases the GIL);
- kept pixels are lifted to world points in numpy, in the torch path's order (view, then row-major pixel).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ramvsnet.pointcloud.levels import ConsistencyLevel
from ramvsnet.pointcloud.run_views import RunViews

try:
    from ramvsnet.pointcloud import _consistency as _kernel
except ImportError:  # built without a C compiler: fusion uses the torch path
    _kernel = None

__all__ = ["available", "check_view_native", "fuse_masks_native", "source_geometry", "world_points"]


def available() -> bool:
    """Whether the native consistency kernel was built and imports."""
    return _kernel is not None


def _pixel_transform(k_to: np.ndarray, e_to: np.ndarray, k_from: np.ndarray, e_from: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) M and (3,) b with K_to (E_to E_from⁻¹) (d K_from⁻¹ [u, v, 1]) = d M [u, v, 1] + b."""
    rel = e_to @ np.linalg.inv(e_from)
    return k_to @ rel[:3, :3] @ np.linalg.inv(k_from), k_to @ rel[:3, 3]


def source_geometry(ref_k: np.ndarray, ref_e: np.ndarray, src_k: np.ndarray, src_e: np.ndarray) -> np.ndarray:
    """(S, 24) float64 per source: the forward matrix and offset (reference pixel·depth → source pixel·depth),
    then the backward ones (source → reference), each matrix row-major, as the C kernel reads them."""
    rows = []
    for k, e in zip(src_k, src_e):
        m_fwd, b_fwd = _pixel_transform(k, e, ref_k, ref_e)
        m_bwd, b_bwd = _pixel_transform(ref_k, ref_e, k, e)
        rows.append(np.concatenate([m_fwd.ravel(), b_fwd, m_bwd.ravel(), b_bwd]))
    return np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(len(rows), 24))


def _address(array: np.ndarray) -> int:
    return int(array.ctypes.data)


def check_view_native(depth: np.ndarray, confidence: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray,
                      source_depths: list[np.ndarray], source_intrinsics: np.ndarray,
                      source_extrinsics: np.ndarray, levels: tuple[ConsistencyLevel, ...], min_confidence: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The photometric filter and the geometric check of one reference view (the C loop).

    Args:
        depth, confidence: (H, W) float32 reference depth (scene units, 0 = none) and confidence.
        intrinsic, extrinsic: (3, 3) K and (4, 4) world→camera of the reference view.
        source_depths: S (H, W) float32 C-contiguous source depths (0 = none); source_intrinsics (S, 3, 3),
            source_extrinsics (S, 4, 4).
        levels: consistency levels, tight to loose.
        min_confidence: pixels below it are not checked.

    Returns:
        (H, W) bool kept pixels and (H, W) float32 averaged depth of the kept pixels (0 elsewhere).
    """
    if _kernel is None:
        raise RuntimeError("the native consistency kernel is not built (see ramvsnet.pointcloud.native_fusion)")
    h, w = depth.shape
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    confidence = np.ascontiguousarray(confidence, dtype=np.float32)
    sources = [np.ascontiguousarray(s, dtype=np.float32) for s in source_depths]
    if any(s.shape != (h, w) for s in sources):
        raise ValueError("every source depth map must have the reference's size")
    geometry = source_geometry(np.asarray(intrinsic, np.float64), np.asarray(extrinsic, np.float64),
                               np.asarray(source_intrinsics, np.float64), np.asarray(source_extrinsics, np.float64))
    level_table = np.array([[lvl.min_views, lvl.max_reproj_px, lvl.max_rel_depth] for lvl in levels],
                           dtype=np.float64)
    mask = np.empty((h, w), dtype=np.uint8)
    fused = np.empty((h, w), dtype=np.float32)
    _kernel.check_view(_address(depth), _address(confidence), tuple(_address(s) for s in sources),
                       _address(geometry), _address(level_table), len(levels), _address(mask), _address(fused),
                       h, w, float(min_confidence))
    return mask.view(np.bool_), fused


def _threads() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def fuse_masks_native(views: RunViews, jobs: dict[int, tuple[list[int], tuple[ConsistencyLevel, ...]]],
                      min_confidence: float, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Kept masks and fused depths of every view, the views in parallel threads.

    Args:
        views: the run's views.
        jobs: reference view index → (its source indices, its usable levels); views not listed keep nothing.
        min_confidence: the photometric threshold.
        progress: show a progress bar over views.

    Returns:
        (V, H, W) bool masks and (V, H, W) float32 fused depths (0 where not kept).
    """
    v, h, w = views.depths.shape
    depths = np.ascontiguousarray(views.depths, dtype=np.float32)
    masks = np.zeros((v, h, w), dtype=bool)
    fused = np.zeros((v, h, w), dtype=np.float32)

    def run(ref: int) -> int:
        sources, levels = jobs[ref]
        masks[ref], fused[ref] = check_view_native(
            depths[ref], views.confidences[ref], views.intrinsics[ref], views.extrinsics[ref],
            [depths[s] for s in sources], views.intrinsics[sources], views.extrinsics[sources], levels,
            min_confidence)
        return ref

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="fuse", unit="view")
    with ThreadPoolExecutor(max_workers=min(_threads(), max(len(jobs), 1))) as pool:
        for _ in pool.map(run, sorted(jobs)):
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    return masks, fused


def world_points(masks: np.ndarray, depths: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The kept pixels lifted to the world: Rᵀ (d K⁻¹ [u, v, 1]ᵀ − t).

    Args:
        masks: (V, H, W) bool; depths (V, H, W) scene units; intrinsics (V, 3, 3); extrinsics (V, 4, 4)
            world→camera.

    Returns:
        (N, 3) float32 world points and (N,) int64 view index, in view order then row-major pixel order.
    """
    v, h, w = masks.shape
    chunks, index = [], []
    for view in range(v):
        flat = np.flatnonzero(masks[view])
        if not flat.size:
            continue
        d = depths[view].reshape(-1)[flat].astype(np.float64)
        pixels = np.stack([flat % w, flat // w, np.ones_like(flat)]).astype(np.float64)  # (3, M)
        cam = (np.linalg.inv(np.asarray(intrinsics[view], np.float64)) @ pixels) * d
        rotation, translation = np.asarray(extrinsics[view][:3, :3], np.float64), extrinsics[view][:3, 3]
        chunks.append((rotation.T @ (cam - translation[:, None])).T.astype(np.float32))
        index.append(np.full(flat.size, view, dtype=np.int64))
    if not chunks:
        return np.zeros((0, 3), np.float32), np.zeros(0, np.int64)
    return np.concatenate(chunks), np.concatenate(index)
