"""Depth-map fusion on the CPU without torch: the consistency check in C, the rest in numpy.

:func:`fuse_native` gives what the torch path of
:func:`ramvsnet.pointcloud.fusion.fuse_views` gives (the same masks up to pixels whose round trip lands within float
rounding of a threshold, tested) for a fraction of the time and without importing torch, which alone was about half
of what ``ramvsnet fuse`` took:

- the per-pixel work, the photometric filter, the round trip through every source and the consistency levels, is
  one C loop per reference view (``ramvsnet/pointcloud/_consistency.c``, built by the normal install), in float32
  per pixel like the torch path, with no intermediate beyond one row of (sources × pixels);
- the camera algebra (two 3×3 matrices and two offsets per source) is folded here in float64, once per view;
- views run in parallel threads (the C loop releases the GIL);
- the same loop lifts each kept pixel to its world point and copies its colour, in the torch path's order (view,
  then row-major pixel), so no (V, H, W, 3) map or boolean gather follows.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ramvsnet.io.parallel_reads import usable_cpus
from ramvsnet.pointcloud.fusion import FusedCloud, ViewJobs
from ramvsnet.pointcloud.levels import ConsistencyLevel
from ramvsnet.pointcloud.run_views import RunViews

try:
    from ramvsnet.pointcloud import _consistency as _kernel
except ImportError:  # built without a C compiler: fusion uses the torch path
    _kernel = None

__all__ = ["NativeView", "available", "check_view_native", "fuse_native", "source_geometry"]


def available() -> bool:
    """Whether the native consistency kernel was built and imports."""
    return _kernel is not None


def _pixel_transform(k_to: np.ndarray, e_to: np.ndarray, k_from: np.ndarray, e_from: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) M and (3,) b with K_to (E_to E_from⁻¹) (d K_from⁻¹ [u, v, 1]) = d M [u, v, 1] + b: the numpy twin of
    :func:`~ramvsnet.geometry.warping.plane_sweep_matrices`, since fusion without θ never imports torch."""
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


@dataclass(frozen=True)
class NativeView:
    """What the C loop gives for one reference view.

    Attributes:
        mask: (H, W) bool kept pixels.
        depth: (H, W) float32 averaged depth of the kept pixels, 0 elsewhere.
        points: (N, 3) float32 world points of the kept pixels in row-major order, or None when no image was given.
        colors: (N, 3) uint8 their RGB, or None.
    """

    mask: np.ndarray
    depth: np.ndarray
    points: np.ndarray | None = None
    colors: np.ndarray | None = None


def check_view_native(depth: np.ndarray, confidence: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray,
                      source_depths: list[np.ndarray], source_intrinsics: np.ndarray,
                      source_extrinsics: np.ndarray, levels: tuple[ConsistencyLevel, ...], min_confidence: float,
                      image: np.ndarray | None = None) -> NativeView:
    """The photometric filter and the geometric check of one reference view (the C loop).

    Args:
        depth, confidence: (H, W) float32 reference depth (scene units, 0 = none) and confidence.
        intrinsic, extrinsic: (3, 3) K and (4, 4) world→camera of the reference view.
        source_depths: S (H, W) float32 C-contiguous source depths (0 = none); source_intrinsics (S, 3, 3),
            source_extrinsics (S, 4, 4).
        levels: consistency levels, tight to loose.
        min_confidence: pixels below it are not checked.
        image: (H, W, 3) uint8 RGB of the reference view: the kept pixels also come back as world points
            Rᵀ (d K⁻¹ [u, v, 1]ᵀ − t) with these colours.

    Returns:
        A :class:`NativeView`.
    """
    if _kernel is None:
        raise RuntimeError("the native consistency kernel is not built (see ramvsnet.pointcloud.native_fusion)")
    h, w = depth.shape
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    confidence = np.ascontiguousarray(confidence, dtype=np.float32)
    sources = [np.ascontiguousarray(s, dtype=np.float32) for s in source_depths]
    if any(s.shape != (h, w) for s in sources):
        raise ValueError("every source depth map must have the reference's size")
    k, e = np.asarray(intrinsic, np.float64), np.asarray(extrinsic, np.float64)
    geometry = source_geometry(k, e, np.asarray(source_intrinsics, np.float64),
                               np.asarray(source_extrinsics, np.float64))
    level_table = np.array([[lvl.min_views, lvl.max_reproj_px, lvl.max_rel_depth] for lvl in levels],
                           dtype=np.float64)
    mask = np.empty((h, w), dtype=np.uint8)
    fused = np.empty((h, w), dtype=np.float32)
    points = colors = to_world = None
    if image is not None:
        image = np.ascontiguousarray(image, dtype=np.uint8)
        if image.shape != (h, w, 3):
            raise ValueError(f"image is {image.shape}, expected {(h, w, 3)}")
        rotation_t = e[:3, :3].T
        to_world = np.ascontiguousarray(np.concatenate([(rotation_t @ np.linalg.inv(k)).ravel(),
                                                        -rotation_t @ e[:3, 3]]), dtype=np.float64)
        points = np.empty((h * w, 3), dtype=np.float32)
        colors = np.empty((h * w, 3), dtype=np.uint8)
    kept = _kernel.check_view(_address(depth), _address(confidence), tuple(_address(s) for s in sources),
                              _address(geometry), _address(level_table), len(levels), _address(mask),
                              _address(fused), h, w, float(min_confidence),
                              *(0, 0, 0, 0) if image is None else
                              (_address(image), _address(to_world), _address(points), _address(colors)))
    if points is None:
        return NativeView(mask.view(np.bool_), fused)
    return NativeView(mask.view(np.bool_), fused, points[:kept].copy(), colors[:kept].copy())


def fuse_native(views: RunViews, jobs: ViewJobs, min_confidence: float, progress: bool = False) -> FusedCloud:
    """Every view's check and points, the views in parallel threads.

    Args:
        views: the run's views.
        jobs: reference view index → (its source indices, its usable levels); views not listed keep nothing.
        min_confidence: the photometric threshold.
        progress: show a progress bar over views.

    Returns:
        The :class:`~ramvsnet.pointcloud.fusion.FusedCloud`, points in view order, then row-major pixel order.
    """
    v, h, w = views.depths.shape
    depths = np.ascontiguousarray(views.depths, dtype=np.float32)
    masks = np.zeros((v, h, w), dtype=bool)
    fused = np.zeros((v, h, w), dtype=np.float32)
    points: dict[int, np.ndarray] = {}
    colors: dict[int, np.ndarray] = {}

    def run(ref: int) -> int:
        sources, levels = jobs[ref]
        result = check_view_native(depths[ref], views.confidences[ref], views.intrinsics[ref], views.extrinsics[ref],
                                   [depths[s] for s in sources], views.intrinsics[sources],
                                   views.extrinsics[sources], levels, min_confidence, image=views.images[ref])
        masks[ref], fused[ref] = result.mask, result.depth
        points[ref], colors[ref] = result.points, result.colors
        return ref

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="fuse", unit="view")
    with ThreadPoolExecutor(max_workers=min(usable_cpus(), max(len(jobs), 1))) as pool:
        for _ in pool.map(run, sorted(jobs)):
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    order = sorted(points)
    counts = [len(points[ref]) for ref in order]
    if not order:
        return FusedCloud(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), np.zeros(0, np.int64), masks,
                          fused)
    return FusedCloud(points=np.concatenate([points[ref] for ref in order]),
                      colors=np.concatenate([colors[ref] for ref in order]),
                      view_index=np.repeat(np.array(order, dtype=np.int64), counts), masks=masks, depths=fused)
