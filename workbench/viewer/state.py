"""The workbench's view-model: everything the GUI shows, computed without a server (pure and tested).

:class:`RunViewer` wraps one run (:class:`workbench.viewer.run_data.RunData`): it caches each view's volumes as
torch tensors (an LRU of at most :attr:`RunViewer.cache_views` views and :attr:`RunViewer.cache_bytes` bytes),
re-fuses a stage's depth for a θ, turns depth maps into coloured world points, and extracts the curves, planes and
slices of the volumes. The free functions are the numerical pieces, each tested against a direct numpy computation.

Memory on large runs (49 views of 1152×864: about 240 MB of float32 volumes per view): a view's volumes are read
only when that view is shown (or its θ sweep computed), never for the other views' points, which need only the
stored depth maps and the stage shapes of the volume headers; every other per-view cache (world rays, the
geometric check's source depths, depth at θ = 1, point counts) is a small bounded LRU, and the other views' points
are back-projected and coloured at the kept pixels only (:meth:`RunViewer.stored_cloud`), never on whole grids.

A run without volumes (``infer`` without ``--save-volumes``) has one pseudo-stage, the stored depth map at the
run's resolution: :meth:`RunViewer.depth` returns it at every θ, and there are no curves, planes, slices, kept mass
or θ sweep.

Stage resolution: stage s of S has stride 2^(S−s) (the last stage is at the run's resolution); stage pixel j sits
at full-resolution pixel stride·j (ARCHITECTURE.md), so full-res pixel (u, v) maps to stage pixel
(round(u/stride), round(v/stride)) and a full-res map is taken to stage s by ``map[::stride, ::stride]``.
"""

from __future__ import annotations

import dataclasses
import enum
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ramvsnet.data.transforms import resize_nearest
from ramvsnet.evaluation.depth_metrics import depth_metrics
from ramvsnet.evaluation.stage_depth import StageWindowMisses, gt_outside_window, stage_window_misses
from ramvsnet.geometry.projection import camera_to_world, depth_to_world, scale_intrinsics_for_stride
from ramvsnet.geometry.stage_grid import to_stage_grid
from ramvsnet.models.fusion import FusionRule
from ramvsnet.pointcloud.consistency import pad_source_depths
from ramvsnet.pointcloud.fusion import FusionConfig, check_view
from ramvsnet.pointcloud.refusion import refuse_depth_and_mass
from ramvsnet.regions import PRECEDENCE, REGION_COLOURS, REGION_NAMES, exclusive_masks, region_labels
from workbench.viewer.picking import FrustumPlane, frustum_fov_aspect, frustum_plane_depth
from workbench.viewer.run_data import RunData, ViewData

__all__ = [
    "REGION_NAMES",
    "ColorMode",
    "PixelCurve",
    "RegionStats",
    "RunViewer",
    "StageTensors",
    "THETA_GRID",
    "ThetaSweep",
    "ViewCloud",
    "VolumeSlice",
    "WindowStat",
    "colorize",
    "depth_error",
    "keep_fraction",
    "plane_index_of_depth",
    "region_labels",
    "occlusion_colours",
    "region_statistics",
    "stage_depth",
    "subsample_pixels",
    "theta_effect",
    "window_colours",
    "world_rays",
]

# REGION_NAMES (label → name), REGION_COLOURS and region_labels (boundary wins on overlap): ramvsnet.regions.
_OUTLIER_COLOR = np.array([255, 0, 40], dtype=np.uint8)
#: Frustum size (scene units) as a fraction of the run's median depth: small enough not to hide the scene.
FRUSTUM_SCALE_OF_DEPTH = 0.08
#: Outlier colours of the θ-effect option: θ-fusion at the current θ moved the point closer to GT than θ = 1 (the
#: plain expectation) puts it, or farther; an unchanged outlier keeps :data:`_OUTLIER_COLOR`.
CLOSER_COLOR = np.array([0, 200, 90], dtype=np.uint8)
FARTHER_COLOR = np.array([200, 0, 255], dtype=np.uint8)
#: The window colour mode: a point whose GT lies outside its stage's hypothesis window (the stage cannot reach it),
#: the pixels the recording's ``volumes/{view}/missed`` overlay paints white; cyan here, since the 3D scene's
#: background is white. The others show the image at half brightness.
WINDOW_MISS_COLOR = np.array([0, 190, 255], dtype=np.uint8)
#: θ of the diagnostics sweep (:meth:`RunViewer.theta_sweep`).
THETA_GRID: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(1, 21))
#: Default byte budget of the volume cache (:class:`RunViewer`): four views of 1152×864 (64/32/8 planes, float32
#: probabilities, distances and hypotheses: 239 MB each) fit; the most recent view is always kept.
CACHE_BYTES = 1 << 30
#: Entries of the small per-view caches (world-ray grids, geometric-check sources, depth at θ = 1).
_SMALL_CACHE = 6
#: Entries of the window-miss cache ((view, stage) → (H_s, W_s) bool, at most a few MB each): every view of a
#: DTU-sized run at its last stage.
_WINDOW_CACHE = 64


class ColorMode(str, enum.Enum):
    """How points are coloured."""

    RGB = "rgb"
    CONFIDENCE = "confidence"
    ERROR = "error"
    REGION = "region"
    OCCLUSION = "occlusion"
    WINDOW = "window"


@dataclass(frozen=True)
class StageTensors:
    """One stage's volumes of one view as float32 torch tensors (D, H_s, W_s); ``sdf`` is None for casmvsnet."""

    prob: torch.Tensor
    sdf: torch.Tensor | None
    hypotheses: torch.Tensor

    @property
    def shape(self) -> tuple[int, int, int]:
        d, h, w = self.prob.shape
        return int(d), int(h), int(w)

    @property
    def nbytes(self) -> int:
        return sum(t.numel() * t.element_size() for t in (self.prob, self.sdf, self.hypotheses) if t is not None)


@dataclass(frozen=True)
class PixelCurve:
    """P and S over the hypotheses of one stage at one pixel.

    Attributes:
        stage: 1-based stage number.
        pixel: (u, v) at the stage's resolution.
        hypotheses: (D_s,) depths, scene units.
        prob: (D_s,) probabilities.
        sdf: (D_s,) signed distance (tanh range), or None.
        depth: θ-fused depth of the stage at the pixel, scene units.
    """

    stage: int
    pixel: tuple[int, int]
    hypotheses: np.ndarray
    prob: np.ndarray
    sdf: np.ndarray | None
    depth: float


@dataclass(frozen=True)
class VolumeSlice:
    """The volumes along one image row or column of one stage.

    Attributes:
        axis: "row" or "column".
        index: the row (or column) at the stage's resolution.
        prob, sdf, hypotheses: (D_s, N) over hypothesis × pixel along the line (sdf None for casmvsnet).
        depth: (N,) θ-fused depth along the line; gt_depth: (N,) GT (0 = unknown) or None.
        depth_index, gt_index: (N,) the two depths as fractional plane indices (NaN outside the hypotheses).
    """

    axis: str
    index: int
    prob: np.ndarray
    sdf: np.ndarray | None
    hypotheses: np.ndarray
    depth: np.ndarray
    gt_depth: np.ndarray | None
    depth_index: np.ndarray
    gt_index: np.ndarray | None


@dataclass(frozen=True)
class RegionStats:
    """Depth error of one region of one view (pixels with GT and a prediction).

    Attributes:
        region: a name of :data:`REGION_NAMES`, or "all".
        pixels: number of pixels with GT.
        mean_error, median_error: of |depth − GT|, scene units (NaN when ``pixels`` is 0).
        outlier_fraction: share of those pixels with error > the threshold.
    """

    region: str
    pixels: int
    mean_error: float
    median_error: float
    outlier_fraction: float


@dataclass(frozen=True)
class ThetaSweep:
    """AbsRel of one view's last-stage θ-fused depth against GT, per region, over a θ grid.

    Attributes:
        thetas: (T,) θ values.
        abs_rel: region → (T,) AbsRel (mean |depth − GT| / GT over the region's GT pixels; a pixel θ-fusion leaves
            without depth counts as an error of GT, as in ``ramvsnet eval``): "all", then the regions of
            :data:`ramvsnet.regions.PRECEDENCE` when the scene has region masks, and "occluded" where the view's
            sources have GT too (NaN where a region has no GT pixel).
        pixels: region → GT pixels counted.
    """

    thetas: np.ndarray
    abs_rel: dict[str, np.ndarray]
    pixels: dict[str, int]


@dataclass(frozen=True)
class ViewCloud:
    """Coloured world points of one view's depth map.

    Attributes:
        points: (N, 3) float32 world points, scene units.
        colors: (N, 3) uint8 RGB.
        pixels: (N,) int64 flat pixel index (v·W_s + u) at the stage's resolution.
    """

    points: np.ndarray
    colors: np.ndarray
    pixels: np.ndarray


# ---------------------------------------------------------------------------------------------- numerical pieces


def stage_depth(stage: StageTensors, theta: float, rule: FusionRule | None = None, stage_index: int = -1,
                num_stages: int = 3) -> torch.Tensor:
    """(H_s, W_s) θ-fused depth of a stage (:func:`ramvsnet.pointcloud.refusion.refuse_depth`, which equals
    :func:`ramvsnet.models.fusion.theta_fusion`) under the run's ``rule`` (fusion stages, fallback, ε; default:
    every stage fuses, fallback to all planes); without a distance volume the plain expectation."""
    return stage_depth_and_mass(stage, theta, rule, stage_index, num_stages)[0]


def stage_depth_and_mass(stage: StageTensors, theta: float, rule: FusionRule | None = None, stage_index: int = -1,
                         num_stages: int = 3) -> tuple[torch.Tensor, torch.Tensor | None]:
    """:func:`stage_depth` and the (H_s, W_s) kept probability mass (None without a distance volume)."""
    if stage.sdf is None:
        return (stage.prob * stage.hypotheses).sum(0) / stage.prob.sum(0), None
    rule = rule if rule is not None else FusionRule(theta)
    index = stage_index % num_stages
    if not rule.fuses(index, num_stages):
        return (stage.prob * stage.hypotheses).sum(0) / stage.prob.sum(0), torch.ones_like(stage.prob[0])
    return refuse_depth_and_mass(stage.prob, stage.sdf, stage.hypotheses, theta, rule.fallback_at(index, num_stages),
                                 rule.min_kept_mass)


def world_rays(intrinsic: np.ndarray, extrinsic: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """(H·W, 3) float32 world-space ray per pixel, row-major, scaled so that point = centre + depth · ray.

    ray = Rᵀ K⁻¹ [u, v, 1]ᵀ (camera z = 1): :func:`ramvsnet.geometry.projection.depth_to_world` at depth 1 minus
    its point at depth 0 (the centre), in float64.
    """
    k, e = (torch.from_numpy(np.asarray(a, dtype=np.float64))[None] for a in (intrinsic, extrinsic))
    unit = depth_to_world(torch.ones((1, *size), dtype=torch.float64), k, e)[0].reshape(-1, 3)
    centre = depth_to_world(torch.zeros((1, 1, 1), dtype=torch.float64), k, e)[0, 0, 0]
    return (unit - centre).to(torch.float32).contiguous()


def depth_error(depth: np.ndarray, gt: np.ndarray | None) -> np.ndarray | None:
    """(H, W) |depth − GT| where GT > 0 and depth > 0, NaN elsewhere; None without GT."""
    if gt is None:
        return None
    valid = (gt > 0) & (depth > 0)
    return np.where(valid, np.abs(depth - gt), np.nan).astype(np.float32)


def region_statistics(error: np.ndarray, labels: np.ndarray, threshold: float,
                      hidden: np.ndarray | None = None) -> list[RegionStats]:
    """Per-region error statistics ("all" first, then each of :data:`REGION_NAMES`, then with ``hidden``
    "occluded": the pixels hidden from at least one source view, and "unoccluded").

    Args:
        error: (H, W) |depth − GT|, NaN where unknown.
        labels: (H, W) region labels.
        threshold: outlier threshold, scene units.
        hidden: (H, W) how many source views hide each pixel's GT point (:meth:`RunViewer.occlusion`), or None.
    """
    valid = np.isfinite(error)
    masks = [("all", valid)] + [(n, valid & (labels == i)) for i, n in enumerate(REGION_NAMES)]
    if hidden is not None:
        masks += [("occluded", valid & (hidden > 0)), ("unoccluded", valid & (hidden == 0))]
    out = []
    for name, mask in masks:
        values = error[mask]
        if values.size == 0:
            out.append(RegionStats(name, 0, float("nan"), float("nan"), float("nan")))
            continue
        out.append(RegionStats(name, int(values.size), float(values.mean()), float(np.median(values)),
                               float((values > threshold).mean())))
    return out


def plane_index_of_depth(hypotheses: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Fractional plane index of a depth per pixel: i + t where depth = (1−t)·h_i + t·h_(i+1).

    Args:
        hypotheses: (D, N) increasing depths along D per pixel.
        depth: (N,) depths.

    Returns:
        (N,) float32 in [0, D−1]; NaN where depth ≤ 0 or outside [h_0, h_(D−1)].
    """
    d = hypotheses.shape[0]
    below = (hypotheses <= depth[None]).sum(0)  # planes at or before the depth
    lower = np.clip(below - 1, 0, max(d - 2, 0))
    cols = np.arange(depth.shape[0])
    h0 = hypotheses[lower, cols]
    h1 = hypotheses[np.minimum(lower + 1, d - 1), cols]
    gap = np.where(h1 > h0, h1 - h0, 1.0)
    index = lower + np.clip((depth - h0) / gap, 0.0, 1.0)
    inside = (depth > 0) & (depth >= hypotheses[0]) & (depth <= hypotheses[-1])
    return np.where(inside, index, np.nan).astype(np.float32)


_SUBSAMPLE_KEY = np.uint64(2654435761)


def subsample_pixels(pixels: np.ndarray, view_id: int, fraction: float) -> np.ndarray:
    """(N,) bool: keep about ``fraction`` of the flat pixel indices ``pixels``, the same ones every time for a
    view (a multiplicative hash of view and pixel, no RNG state), so points do not flicker as settings change."""
    if fraction >= 1.0:
        return np.ones(pixels.shape, dtype=bool)
    key = (pixels.astype(np.uint64) * _SUBSAMPLE_KEY + np.uint64(view_id * 40503 + 1)) % np.uint64(1 << 32)
    return key < np.uint64(fraction * (1 << 32))


def keep_fraction(count: int, max_points: int) -> float:
    """Fraction of points to keep so at most about ``max_points`` of ``count`` are shown."""
    return 1.0 if count <= max_points else max_points / count


def theta_effect(error: np.ndarray | None, error_at_one: np.ndarray | None, gt: np.ndarray | None) -> np.ndarray | None:
    """(H, W) int8 per pixel: −1 where the depth at θ is closer to GT than the depth at θ = 1, +1 where farther,
    0 where equal (within 10⁻⁶ of GT) or unknown (no GT, or no depth at either θ); None without GT.

    Args:
        error, error_at_one: (H, W) |depth − GT| at θ and at θ = 1 (:func:`depth_error`; NaN where unknown).
        gt: (H, W) GT depth.
    """
    if error is None or error_at_one is None or gt is None:
        return None
    diff = error - error_at_one
    known = np.isfinite(diff)
    tolerance = 1e-6 * np.abs(gt)
    out = np.zeros(error.shape, dtype=np.int8)
    out[known & (diff < -tolerance)] = -1
    out[known & (diff > tolerance)] = 1
    return out


def _colormap(values: np.ndarray, vmin: float, vmax: float) -> np.ndarray:
    """(N,) values → (N, 3) uint8 RGB with the turbo colormap (NaN → black)."""
    span = max(vmax - vmin, 1e-12)
    scaled = np.clip((np.nan_to_num(values, nan=vmin) - vmin) / span, 0.0, 1.0)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1]
    out = lut[(scaled * 255).astype(np.uint8)]
    out[~np.isfinite(values)] = 0
    return out


#: Colours of the occlusion mode: GT point seen by every source in whose image it lies; no GT.
SEEN_COLOR = np.array([205, 205, 205], dtype=np.uint8)
NO_GT_COLOR = np.array([70, 70, 70], dtype=np.uint8)
#: Hidden from one source view … from all of them (interpolated for the counts between).
HIDDEN_COLORS = (np.array([250, 200, 40], dtype=np.float64), np.array([150, 30, 200], dtype=np.float64))


def occlusion_colours(hidden: np.ndarray, sources: int) -> np.ndarray:
    """(N, 3) uint8 colours of points by how many of ``sources`` source views hide their GT point (``hidden``
    (N,), −1 where unknown): light grey for none, yellow for one to purple for all, dark grey without GT."""
    hidden = np.asarray(hidden)
    out = np.tile(SEEN_COLOR, (hidden.size, 1))
    out[hidden < 0] = NO_GT_COLOR
    some = hidden > 0
    if some.any():
        t = (np.clip(hidden[some], 1, max(1, sources)) - 1) / max(1, sources - 1)
        out[some] = np.rint(HIDDEN_COLORS[0] + (HIDDEN_COLORS[1] - HIDDEN_COLORS[0]) * t[:, None]).astype(np.uint8)
    return out


def window_colours(missed: np.ndarray, image: np.ndarray) -> np.ndarray:
    """(N, 3) uint8: :data:`WINDOW_MISS_COLOR` where ``missed`` (N,) bool (GT outside the stage's window), else the
    image colour ``image`` (N, 3) uint8 at half brightness."""
    out = (np.asarray(image, dtype=np.uint8) // 2).astype(np.uint8)
    out[np.asarray(missed, dtype=bool)] = WINDOW_MISS_COLOR
    return out


@dataclass(frozen=True)
class WindowStat:
    """Where one stage's hypothesis window misses GT in one view, against the last stage's depth at θ.

    Attributes:
        stage: 1 (coarsest) to the number of stages.
        gt_in_window: share of the stage's GT pixels whose depth lies inside its window [d_0, d_{D−1}].
        error_share_outside: share of the depth's summed relative error |d − d_gt| / d_gt on pixels whose GT lies
            outside this stage's window (brought to the depth's grid); None when that error is 0.
    """

    stage: int
    gt_in_window: float
    error_share_outside: float | None


def colorize(mode: ColorMode, pixels: np.ndarray, image: np.ndarray, confidence: np.ndarray,
             error: np.ndarray | None, labels: np.ndarray, outlier_threshold: float | None = None,
             effect: np.ndarray | None = None, hidden: np.ndarray | None = None, sources: int = 0,
             missed: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) uint8 colours of the points at flat ``pixels`` of a view's maps (all (H_s, W_s[, 3])).

    RGB: the image; CONFIDENCE: turbo over [0, 1]; ERROR: turbo over [0, 2·threshold] (grey without GT);
    REGION: the colours of :data:`ramvsnet.regions.REGIONS`; OCCLUSION: :func:`occlusion_colours` of ``hidden`` (grey
    without it); WINDOW: :func:`window_colours` of ``missed`` (grey without it). Points whose error exceeds
    ``outlier_threshold`` are red in every mode, except the WINDOW mode's cyan ones: there red means the window held
    GT and the stage still missed it, cyan that the window had lost it. With ``effect`` (:func:`theta_effect`)
    outliers θ-fusion moved closer to GT than θ = 1 are :data:`CLOSER_COLOR` and those it moved farther
    :data:`FARTHER_COLOR` (unchanged ones stay red).
    """
    if mode is ColorMode.RGB:
        colors = image.reshape(-1, 3)[pixels]
    elif mode is ColorMode.CONFIDENCE:
        colors = _colormap(confidence.reshape(-1)[pixels], 0.0, 1.0)
    elif mode is ColorMode.ERROR and error is not None:
        top = 2.0 * outlier_threshold if outlier_threshold else float(np.nanmax(error, initial=1.0))
        colors = _colormap(error.reshape(-1)[pixels], 0.0, top)
        colors[~np.isfinite(error.reshape(-1)[pixels])] = 128
    elif mode is ColorMode.ERROR:
        colors = np.full((pixels.size, 3), 128, dtype=np.uint8)
    elif mode is ColorMode.OCCLUSION:
        colors = (np.full((pixels.size, 3), 128, dtype=np.uint8) if hidden is None
                  else occlusion_colours(hidden.reshape(-1)[pixels], sources))
    elif mode is ColorMode.WINDOW:
        colors = (np.full((pixels.size, 3), 128, dtype=np.uint8) if missed is None
                  else window_colours(missed.reshape(-1)[pixels], image.reshape(-1, 3)[pixels]))
    else:
        colors = REGION_COLOURS[labels.reshape(-1)[pixels]]
    if outlier_threshold is not None and error is not None:
        colors = colors.copy()
        outlier = error.reshape(-1)[pixels] > outlier_threshold
        if mode is ColorMode.WINDOW and missed is not None:  # cyan (lost before the stage) stays cyan
            outlier &= ~missed.reshape(-1)[pixels]
        colors[outlier] = _OUTLIER_COLOR
        if effect is not None:
            moved = effect.reshape(-1)[pixels]
            colors[outlier & (moved < 0)] = CLOSER_COLOR
            colors[outlier & (moved > 0)] = FARTHER_COLOR
    return np.ascontiguousarray(colors, dtype=np.uint8)


def image_of(values: np.ndarray, vmin: float | None = None, vmax: float | None = None) -> np.ndarray:
    """(H, W) values → (H, W, 3) uint8 turbo image over [vmin, vmax] (defaults: finite min and max)."""
    finite = values[np.isfinite(values)]
    lo = float(finite.min()) if vmin is None and finite.size else (vmin or 0.0)
    hi = float(finite.max()) if vmax is None and finite.size else (vmax if vmax is not None else 1.0)
    return _colormap(values.reshape(-1), lo, hi).reshape(*values.shape, 3)


# --------------------------------------------------------------------------------------------------- the run model


class RunViewer:
    """Computations on one run for the workbench; holds caches, no GUI.

    Args:
        data: the run (:func:`workbench.viewer.run_data.load_run_data`).
        cache_views: how many views' volumes stay in memory at most (LRU).
        cache_bytes: the most bytes the cached volumes may take (LRU; the most recent view is always kept).
    """

    def __init__(self, data: RunData, cache_views: int = 4, cache_bytes: int = CACHE_BYTES) -> None:
        self.data = data
        self.cache_views = cache_views
        self.cache_bytes = cache_bytes
        self._volumes: OrderedDict[int, list[StageTensors]] = OrderedDict()
        self._rays: OrderedDict[tuple[int, int], torch.Tensor] = OrderedDict()
        self._labels: dict[int, np.ndarray] = {}
        self._occlusion: dict[int, tuple[np.ndarray | None, int]] = {}
        self._stage_shapes: dict[int, list[tuple[int, int, int]]] = {}
        self._sources: OrderedDict[tuple[int, int], tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = OrderedDict()
        self._sweeps: dict[tuple[int, tuple[float, ...]], ThetaSweep | None] = {}
        self._at_one: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()  # (view, stage) → depth at θ = 1
        self._counts: dict[tuple[int, float], int] = {}  # (view, min confidence) → stored points
        self._windows: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()  # (view, stage) → window misses
        self._window_misses: OrderedDict[tuple[int, tuple[int, ...]], list[StageWindowMisses]] = OrderedDict()
        median_depth = float(np.median([np.median(v.depth[v.depth > 0]) if (v.depth > 0).any() else 1.0
                                        for v in data.views]))
        self.frustum_scale = FRUSTUM_SCALE_OF_DEPTH * median_depth

    # ------------------------------------------------------------------ caches

    @property
    def view_ids(self) -> list[int]:
        return self.data.view_ids

    def view(self, view_id: int) -> ViewData:
        return self.data.view(view_id)

    @property
    def has_volumes(self) -> bool:
        """Whether the run has cached volumes (False: one pseudo-stage, the stored depth maps; see the module)."""
        return self.data.has_volumes

    def stages(self, view_id: int) -> list[StageTensors]:
        """The view's volumes, all stages, as float32 tensors (read once, then cached; ValueError without
        volumes)."""
        if not self.has_volumes:
            raise ValueError(f"{self.data.name} has no volumes: {self.data.volumes_note}")
        if view_id in self._volumes:
            self._volumes.move_to_end(view_id)
            return self._volumes[view_id]
        stages = [StageTensors(torch.from_numpy(np.ascontiguousarray(s.prob, dtype=np.float32)),
                               None if s.sdf is None else torch.from_numpy(np.ascontiguousarray(s.sdf,
                                                                                                dtype=np.float32)),
                               torch.from_numpy(np.ascontiguousarray(s.hypotheses, dtype=np.float32)))
                  for s in self.data.volumes_of(view_id)]
        self._volumes[view_id] = stages
        while len(self._volumes) > max(self.cache_views, 1) or (
                len(self._volumes) > 1 and self.cached_volume_bytes > self.cache_bytes):
            self._volumes.popitem(last=False)
        return stages

    @property
    def cached_volume_views(self) -> list[int]:
        """The views whose volumes are in memory, least recently used first."""
        return list(self._volumes)

    @property
    def cached_volume_bytes(self) -> int:
        return sum(stage.nbytes for stages in self._volumes.values() for stage in stages)

    def stage_shapes(self, view_id: int) -> list[tuple[int, int, int]]:
        """(D, H_s, W_s) of every stage of the view's volumes; from the headers read at load
        (:attr:`RunData.layouts`) when known, else from the volumes, once; so callers that only need the shapes
        (e.g. the other views' point layer) never load or reload volumes from disk."""
        if not self.has_volumes:
            return [(0, *self.view(view_id).size)]  # the stored depth map, no planes
        if view_id not in self._stage_shapes:
            layout = self.data.layouts.get(view_id)
            self._stage_shapes[view_id] = list(layout.stage_shapes) if layout is not None else \
                [stage.shape for stage in self.stages(view_id)]
        return self._stage_shapes[view_id]

    def has_distance(self, view_id: int) -> bool:
        """Whether the view has a distance volume at its last stage (False: θ does not apply, depth is the
        expectation, there are no S curves, planes or slices; always False without volumes). From the headers read
        at load when known, so asking never reads a view's volumes."""
        if not self.has_volumes:
            return False
        layout = self.data.layouts.get(view_id)
        return layout.has_sdf if layout is not None else self.stages(view_id)[-1].sdf is not None

    def num_stages(self, view_id: int) -> int:
        """Stages of the view's volumes (see :meth:`stage_shapes`)."""
        return len(self.stage_shapes(view_id))

    def stride(self, view_id: int, stage: int) -> int:
        """Pixel stride of 1-based ``stage`` relative to the run's resolution."""
        return 2 ** (self.num_stages(view_id) - stage)

    def window_missed(self, view_id: int, stage: int) -> np.ndarray | None:
        """(H_s, W_s) bool: GT known and outside the stage's hypothesis window [d_0, d_{D−1}] at each stage pixel
        (GT taken at the pixel's own position, as the points and the recording's ``missed`` overlay take it); None
        without GT or volumes. Cached per (view, stage); a view whose volumes are not in memory has only its
        hypotheses read (:attr:`RunData.window_of`), so the other views' points can show the mode."""
        if not self.has_volumes or self.view(view_id).gt_depth is None:
            return None
        key = (view_id, stage)
        if key not in self._windows:
            if view_id in self._volumes or self.data.window_of is None:
                hypotheses = self.stages(view_id)[stage - 1].hypotheses
                low, high = hypotheses[0].numpy(), hypotheses[-1].numpy()
            else:
                low, high = self.data.window_of(view_id, stage)
            gt = self.stage_map(view_id, stage, self.view(view_id).gt_depth)
            self._windows[key] = gt_outside_window(gt, low, high)
            while len(self._windows) > _WINDOW_CACHE:
                self._windows.popitem(last=False)
        self._windows.move_to_end(key)
        return self._windows[key]

    def window_stats(self, view_id: int, depth: np.ndarray) -> list[WindowStat] | None:
        """:class:`WindowStat` of every stage against the last stage's ``depth`` (H, W) (the θ-fused depth shown),
        with GT brought to each grid as ``eval``'s ``stages`` block brings it (one view's share of the run's error
        there); None without GT or volumes."""
        gt_full = self.view(view_id).gt_depth
        if gt_full is None or not self.has_volumes:
            return None
        depth = np.asarray(depth, dtype=np.float32)
        gt = self.stage_map(view_id, self.num_stages(view_id), gt_full)
        scored = np.isfinite(gt) & (gt > 0) & (depth > 0)
        error = np.zeros(depth.shape, np.float64)
        error[scored] = np.abs(depth[scored] - gt[scored]) / gt[scored]
        total = float(error.sum())
        key = (view_id, depth.shape)
        if key not in self._window_misses:  # θ changes the error only: the windows are the view's
            gt_run = resize_nearest(gt_full, *depth.shape)
            self._window_misses[key] = [stage_window_misses(gt_run, stage.hypotheses.numpy())
                                        for stage in self.stages(view_id)]
            while len(self._window_misses) > _SMALL_CACHE:
                self._window_misses.popitem(last=False)
        out = []
        for index, misses in enumerate(self._window_misses[key], start=1):
            valid = int(misses.valid.sum())
            out.append(WindowStat(stage=index,
                                  gt_in_window=1.0 - float(misses.outside.sum()) / valid if valid else float("nan"),
                                  error_share_outside=float(error[misses.outside_at_run & scored].sum()) / total
                                  if total > 0 else None))
        return out

    def occlusion(self, view_id: int) -> tuple[np.ndarray | None, int]:
        """(how many source views hide each pixel's GT point, (H, W) int16, −1 without GT, or None; the number of
        source views): :attr:`RunData.occlusion_of`, computed once per view."""
        if view_id not in self._occlusion:
            self._occlusion[view_id] = self.data.occlusion_of(view_id)
        return self._occlusion[view_id]

    def labels(self, view_id: int) -> np.ndarray:
        if view_id not in self._labels:
            view = self.view(view_id)
            self._labels[view_id] = region_labels(view.textureless, view.boundary, view.size)
        return self._labels[view_id]

    def _stage_intrinsic(self, view_id: int, stage: int) -> np.ndarray:
        s = self.stride(view_id, stage)
        intrinsic = self.view(view_id).intrinsic
        return scale_intrinsics_for_stride(intrinsic, s) if s > 1 else intrinsic

    def rays(self, view_id: int, stage: int) -> torch.Tensor:
        """(H_s·W_s, 3) world rays of the stage's pixel grid (cached for the last few (view, stage) pairs: the
        current view's, which θ re-projects on every change)."""
        key = (view_id, stage)
        if key in self._rays:
            self._rays.move_to_end(key)
            return self._rays[key]
        _, h, w = self.stage_shapes(view_id)[stage - 1]
        rays = self._rays[key] = world_rays(self._stage_intrinsic(view_id, stage), self.view(view_id).extrinsic,
                                            (h, w))
        while len(self._rays) > _SMALL_CACHE:
            self._rays.popitem(last=False)
        return rays

    def rays_at(self, view_id: int, stage: int, pixels: np.ndarray) -> torch.Tensor:
        """(N, 3) float32 world rays of the flat stage pixels ``pixels`` (v·W_s + u): :meth:`rays` at those pixels
        (up to float32 rounding), computed for them alone (elementwise, so a pixel's ray does not depend on the
        others asked for) without building or caching the stage's grid."""
        _, _, w = self.stage_shapes(view_id)[stage - 1]
        u = (pixels % w).astype(np.float64)
        v = (pixels // w).astype(np.float64)
        k = torch.from_numpy(np.asarray(self._stage_intrinsic(view_id, stage), dtype=np.float64))
        e = torch.from_numpy(np.asarray(self.view(view_id).extrinsic, dtype=np.float64))[None]
        cam = torch.linalg.inv(k) @ torch.from_numpy(np.stack([u, v, np.ones_like(u)]))  # K⁻¹ [u, v, 1]ᵀ, (3, N)
        # the ray is the world point at camera depth 1 minus the centre, as world_rays builds it
        rays = camera_to_world(cam[None], e) - camera_to_world(torch.zeros((1, 3, 1), dtype=torch.float64), e)
        return rays[0].T.to(torch.float32).contiguous()

    def full_index(self, view_id: int, stage: int, pixels: np.ndarray) -> np.ndarray:
        """Flat stage pixels → the flat full-resolution pixels they sit at (stage pixel (u, v) is full-resolution
        pixel (stride·u, stride·v)), to index full-resolution maps without taking them to the stage."""
        s = self.stride(view_id, stage)
        if s == 1:
            return pixels
        _, _, w = self.stage_shapes(view_id)[stage - 1]
        width = self.view(view_id).size[1]
        return (pixels // w) * s * width + (pixels % w) * s

    def point_count(self, view_id: int, min_confidence: float) -> int:
        """Pixels of the view's stored depth map with depth > 0 and confidence ≥ ``min_confidence`` (cached)."""
        key = (view_id, float(min_confidence))
        if key not in self._counts:
            if len(self._counts) > 8 * len(self.data.views):
                self._counts.clear()
            view = self.view(view_id)
            self._counts[key] = int(np.count_nonzero((view.depth > 0) & (view.confidence >= min_confidence)))
        return self._counts[key]

    def stage_map(self, view_id: int, stage: int, array: np.ndarray | None) -> np.ndarray | None:
        """A full-resolution (H, W[, C]) map at the stage's resolution (every stride-th pixel: ⌈H / stride⌉ ×
        ⌈W / stride⌉, the stage grid's own shape)."""
        if array is None:
            return None
        return to_stage_grid(array, self.stride(view_id, stage))

    # --------------------------------------------------------------- depth and points

    def depth(self, view_id: int, stage: int, theta: float) -> np.ndarray:
        """(H_s, W_s) float32 θ-fused depth of the stage, scene units (without volumes: the stored depth map, at
        every θ)."""
        if not self.has_volumes:
            return self.view(view_id).depth
        return stage_depth(self.stages(view_id)[stage - 1], theta, self.data.fusion, stage - 1,
                           self.num_stages(view_id)).numpy()

    def kept_mass(self, view_id: int, stage: int, theta: float) -> np.ndarray | None:
        """(H_s, W_s) probability mass of the planes θ-fusion keeps at this θ (None without distance volumes)."""
        return self.depth_and_kept_mass(view_id, stage, theta)[1]

    def depth_and_kept_mass(self, view_id: int, stage: int, theta: float) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`depth` and :meth:`kept_mass` from one re-fusion."""
        if not self.has_volumes:
            return self.view(view_id).depth, None
        depth, mass = stage_depth_and_mass(self.stages(view_id)[stage - 1], theta, self.data.fusion, stage - 1,
                                           self.num_stages(view_id))
        return depth.numpy(), None if mass is None else mass.numpy()

    def error(self, view_id: int, stage: int, depth: np.ndarray) -> np.ndarray | None:
        return depth_error(depth, self.stage_map(view_id, stage, self.view(view_id).gt_depth))

    def theta_effect(self, view_id: int, stage: int, depth: np.ndarray) -> np.ndarray | None:
        """(H_s, W_s) :func:`theta_effect` of a stage's θ-fused ``depth`` against the same stage at θ = 1 (the
        plain expectation); None without GT or distance volumes."""
        if not self.has_distance(view_id):
            return None
        key = (view_id, stage)
        if key not in self._at_one:
            self._at_one[key] = self.depth(view_id, stage, 1.0)
            while len(self._at_one) > _SMALL_CACHE:
                self._at_one.popitem(last=False)
        at_one = self._at_one[key]
        return theta_effect(self.error(view_id, stage, depth), self.error(view_id, stage, at_one),
                            self.stage_map(view_id, stage, self.view(view_id).gt_depth))

    def cloud(self, view_id: int, stage: int, depth: np.ndarray | torch.Tensor, min_confidence: float,
              mode: ColorMode, outlier_threshold: float | None, fraction: float = 1.0,
              effect: np.ndarray | None = None, *, grid_rays: bool = True) -> ViewCloud:
        """Coloured world points of a stage depth map, keeping depth > 0 and confidence ≥ ``min_confidence``, and
        of those about ``fraction`` (:func:`subsample_pixels`, chosen before back-projection and colouring);
        ``effect`` (:meth:`theta_effect`) colours the outliers by θ's effect (:func:`colorize`). The rays come from
        the cached grid of :meth:`rays` (``grid_rays``, for a view re-projected often) or from :meth:`rays_at` at
        the kept pixels only; the colours are computed at the kept pixels only."""
        view = self.view(view_id)
        depth_t = torch.as_tensor(depth).reshape(-1)
        confidence = np.ascontiguousarray(self.stage_map(view_id, stage, view.confidence)).reshape(-1)
        keep = (depth_t > 0) & (torch.from_numpy(confidence) >= min_confidence)
        pixels = torch.nonzero(keep).squeeze(1)
        if fraction < 1.0:
            pixels = pixels[torch.from_numpy(subsample_pixels(pixels.numpy(), view_id, fraction))]
        pixels_np = pixels.numpy()
        center = torch.from_numpy(view.center.astype(np.float32))
        rays = self.rays(view_id, stage)[pixels] if grid_rays else self.rays_at(view_id, stage, pixels_np)
        points = torch.addcmul(center, rays, depth_t[pixels, None])
        colors = self._point_colors(view_id, stage, mode, pixels_np, depth_t.numpy(), confidence,
                                    outlier_threshold, effect)
        return ViewCloud(points=points.numpy(), colors=colors, pixels=pixels_np)

    def _point_colors(self, view_id: int, stage: int, mode: ColorMode, pixels: np.ndarray, depth: np.ndarray,
                      confidence: np.ndarray, outlier_threshold: float | None,
                      effect: np.ndarray | None) -> np.ndarray:
        """:func:`colorize` of the flat stage ``pixels`` from the maps gathered at those pixels (``depth`` and
        ``confidence`` flat at the stage's resolution): the same colours as from the whole maps, without whole-map
        temporaries. The error scale without an outlier threshold spans the whole map's errors, so that case
        colours from the whole maps."""
        view = self.view(view_id)
        if mode is ColorMode.ERROR and not outlier_threshold:
            shape = self.stage_shapes(view_id)[stage - 1][1:]
            return colorize(mode, pixels, self.stage_map(view_id, stage, view.image), confidence,
                            self.error(view_id, stage, depth.reshape(shape)),
                            self.stage_map(view_id, stage, self.labels(view_id)), outlier_threshold, effect)
        full = self.full_index(view_id, stage, pixels)
        gt = view.gt_depth
        error = None if gt is None else depth_error(depth[pixels], gt.reshape(-1)[full])
        labels = self.labels(view_id).reshape(-1)[full] if mode is ColorMode.REGION else \
            np.zeros(pixels.shape, dtype=np.uint8)
        counts, sources = self.occlusion(view_id) if mode is ColorMode.OCCLUSION else (None, 0)
        hidden = None if counts is None else counts.reshape(-1)[full]
        missed = self.window_missed(view_id, stage) if mode is ColorMode.WINDOW else None
        return colorize(mode, np.arange(pixels.shape[0]), view.image.reshape(-1, 3)[full], confidence[pixels], error,
                        labels, outlier_threshold, None if effect is None else effect.reshape(-1)[pixels],
                        hidden=hidden, sources=sources, missed=None if missed is None else missed.reshape(-1)[pixels])

    def stored_cloud(self, view_id: int, min_confidence: float, mode: ColorMode,
                     outlier_threshold: float | None, fraction: float = 1.0) -> ViewCloud:
        """Points of the depth map ``infer`` wrote (θ of run.json), last stage (``fraction`` as in :meth:`cloud`),
        back-projected along :meth:`rays_at` (no ray grid is built or cached for the other views)."""
        return self.cloud(view_id, self.num_stages(view_id), self.view(view_id).depth, min_confidence, mode,
                          outlier_threshold, fraction, grid_rays=False)

    # --------------------------------------------------------------- curves, planes, slices

    def stage_pixel(self, view_id: int, stage: int, u: float, v: float) -> tuple[int, int]:
        """Full-resolution pixel (u, v) → the nearest pixel of the stage grid."""
        s = self.stride(view_id, stage)
        _, h, w = self.stage_shapes(view_id)[stage - 1]
        return int(np.clip(round(u / s), 0, w - 1)), int(np.clip(round(v / s), 0, h - 1))

    def curves(self, view_id: int, u: float, v: float, theta: float) -> list[PixelCurve]:
        """P and S over the hypotheses of every stage at full-resolution pixel (u, v) (none without volumes)."""
        out = []
        if not self.has_volumes:
            return out
        for index, stage in enumerate(self.stages(view_id), start=1):
            su, sv = self.stage_pixel(view_id, index, u, v)
            prob = stage.prob[:, sv, su]
            hyp = stage.hypotheses[:, sv, su]
            sdf = None if stage.sdf is None else stage.sdf[:, sv, su]
            fused = stage_depth(StageTensors(prob[:, None, None], None if sdf is None else sdf[:, None, None],
                                             hyp[:, None, None]), theta, self.data.fusion, index - 1,
                                len(self.stages(view_id)))
            out.append(PixelCurve(stage=index, pixel=(su, sv), hypotheses=hyp.numpy().copy(),
                                  prob=prob.numpy().copy(), sdf=None if sdf is None else sdf.numpy().copy(),
                                  depth=float(fused.reshape(()))))
        return out

    def gt_at(self, view_id: int, u: float, v: float) -> float | None:
        gt = self.view(view_id).gt_depth
        if gt is None:
            return None
        h, w = gt.shape
        value = float(gt[int(np.clip(round(v), 0, h - 1)), int(np.clip(round(u), 0, w - 1))])
        return value if value > 0 else None

    def plane(self, view_id: int, stage: int, index: int) -> tuple[np.ndarray, np.ndarray | None]:
        """(H_s, W_s) P and S of plane ``index`` (0-based) of the stage."""
        volumes = self.stages(view_id)[stage - 1]
        return volumes.prob[index].numpy(), None if volumes.sdf is None else volumes.sdf[index].numpy()

    def volume_slice(self, view_id: int, stage: int, axis: str, index: int, theta: float) -> VolumeSlice:
        """P, S and hypotheses over hypothesis × pixel along a row or column of the stage."""
        if axis not in ("row", "column"):
            raise ValueError(f"axis must be 'row' or 'column', got {axis!r}")
        volumes = self.stages(view_id)[stage - 1]
        pick = (slice(None), index, slice(None)) if axis == "row" else (slice(None), slice(None), index)
        depth_map = self.depth(view_id, stage, theta)
        depth = depth_map[pick[1:]]
        hyp = volumes.hypotheses[pick].numpy()
        gt_map = self.stage_map(view_id, stage, self.view(view_id).gt_depth)
        gt = None if gt_map is None else gt_map[pick[1:]]
        return VolumeSlice(axis=axis, index=index, prob=volumes.prob[pick].numpy(),
                           sdf=None if volumes.sdf is None else volumes.sdf[pick].numpy(), hypotheses=hyp,
                           depth=depth, gt_depth=gt, depth_index=plane_index_of_depth(hyp, depth),
                           gt_index=None if gt is None else plane_index_of_depth(hyp, gt))

    def region_stats(self, view_id: int, depth: np.ndarray, threshold: float) -> list[RegionStats] | None:
        """Statistics of the last-stage ``depth`` against GT; None without GT."""
        stage = self.num_stages(view_id)
        error = self.error(view_id, stage, depth)
        if error is None:
            return None
        hidden = self.occlusion(view_id)[0]
        return region_statistics(error, self.stage_map(view_id, stage, self.labels(view_id)), threshold,
                                 None if hidden is None else self.stage_map(view_id, stage, hidden))

    def theta_sweep_job(self, view_id: int,
                        thetas: tuple[float, ...] = THETA_GRID) -> Callable[[], ThetaSweep | None]:
        """A function computing the view's θ sweep (see :meth:`theta_sweep`) from inputs gathered now (the last
        stage's volumes, GT and region masks). It touches none of the viewer's caches, so it may run on another
        thread while the viewer serves; :meth:`store_theta_sweep` files its result."""
        view = self.view(view_id)
        if view.gt_depth is None or not self.has_distance(view_id):
            return lambda: None
        stage = self.num_stages(view_id)
        volumes, rule = self.stages(view_id)[stage - 1], self.data.fusion
        gt = self.stage_map(view_id, stage, view.gt_depth)
        masks = self._sweep_masks(view_id)

        def job() -> ThetaSweep:
            values: dict[str, list[float]] = {name: [] for name in masks}
            pixels: dict[str, int] = {}
            for theta in thetas:  # a loop over θ; each re-fusion is vectorised
                depth = stage_depth(volumes, float(theta), rule, stage - 1, stage).numpy()
                for name, mask in masks.items():
                    metrics = depth_metrics(depth, gt, mask)
                    values[name].append(metrics.abs_rel)
                    pixels[name] = metrics.pixels
            return ThetaSweep(thetas=np.asarray(thetas, dtype=np.float64),
                              abs_rel={name: np.asarray(v, dtype=np.float64) for name, v in values.items()},
                              pixels=pixels)

        return job

    def cached_theta_sweep(self, view_id: int,
                           thetas: tuple[float, ...] = THETA_GRID) -> tuple[bool, ThetaSweep | None]:
        """(computed?, the sweep) without computing anything."""
        key = (view_id, tuple(thetas))
        return key in self._sweeps, self._sweeps.get(key)

    def store_theta_sweep(self, view_id: int, sweep: ThetaSweep | None,
                          thetas: tuple[float, ...] = THETA_GRID) -> None:
        self._sweeps[(view_id, tuple(thetas))] = sweep

    def theta_sweep(self, view_id: int, thetas: tuple[float, ...] = THETA_GRID) -> ThetaSweep | None:
        """AbsRel per region (:class:`ThetaSweep`) of the view's last-stage depth re-fused at every θ of ``thetas``
        (:func:`stage_depth` under the run's fusion rule, as :meth:`depth`), computed once per view; None without GT
        or distance volumes."""
        done, sweep = self.cached_theta_sweep(view_id, thetas)
        if not done:
            sweep = self.theta_sweep_job(view_id, thetas)()
            self.store_theta_sweep(view_id, sweep, thetas)
        return sweep

    def abs_rel_of(self, view_id: int, depth: np.ndarray) -> dict[str, float] | None:
        """AbsRel per region (the keys of :meth:`theta_sweep`) of a last-stage ``depth`` of the view; None without
        GT."""
        view = self.view(view_id)
        if view.gt_depth is None:
            return None
        gt = self.stage_map(view_id, self.num_stages(view_id), view.gt_depth)
        return {name: depth_metrics(depth, gt, mask).abs_rel for name, mask in self._sweep_masks(view_id).items()}

    def _sweep_masks(self, view_id: int) -> dict[str, np.ndarray | None]:
        """"all" (None: every pixel), then the last stage's masks of the regions of :data:`PRECEDENCE` when the
        view has region masks (:func:`ramvsnet.regions.exclusive_masks`: boundary wins), then "occluded" (pixels
        hidden from a source view, :meth:`occlusion`) when the view has masks and such pixels."""
        view = self.view(view_id)
        masks: dict[str, np.ndarray | None] = {"all": None}
        if view.textureless is None and view.boundary is None:
            return masks
        empty = np.zeros(view.size, dtype=bool)
        regions = exclusive_masks(empty if view.textureless is None else view.textureless,
                                  empty if view.boundary is None else view.boundary)
        stage = self.num_stages(view_id)
        masks.update({r.name: self.stage_map(view_id, stage, regions[r.name]) for r in PRECEDENCE})
        hidden = self.occlusion(view_id)[0]
        if hidden is not None and (hidden > 0).any():  # the pixels some source view cannot see
            masks["occluded"] = self.stage_map(view_id, stage, hidden > 0)
        return masks

    def frustum(self, view_id: int) -> FrustumPlane:
        """Where the view's image is drawn (camera pose, fov, aspect, image-plane depth)."""
        view = self.view(view_id)
        fov, aspect = frustum_fov_aspect(view.intrinsic, view.size)
        return FrustumPlane(rotation=view.extrinsic[:3, :3].T.copy(), position=view.center, fov=fov, aspect=aspect,
                            plane_depth=frustum_plane_depth(fov, aspect, self.frustum_scale), size=view.size)

    # --------------------------------------------------------------- what fusion would keep

    def source_views(self, view_id: int, count: int) -> list[int]:
        """Up to ``count`` other views as geometric-check sources, nearest camera centres first (the viewer has no
        pair.txt scores; for a rig the nearest centres are the best-overlapping views)."""
        center = self.view(view_id).center
        others = [v for v in self.view_ids if v != view_id]
        return sorted(others, key=lambda v: float(np.linalg.norm(self.view(v).center - center)))[:count]

    def fusion_mask(self, view_id: int, depth: np.ndarray, min_confidence: float,
                    config: FusionConfig | None = None) -> np.ndarray | None:
        """(H, W) bool: the pixels of a full-resolution depth map of ``view_id`` that ``ramvsnet fuse`` would keep
        at this depth: confidence ≥ ``min_confidence`` and the geometric check of ``config`` (static level: at
        least ``min_views`` sources, capped at the number of sources, within 1 px and 1 % relative depth) against
        the other views' stored depth maps (``config`` default: :class:`FusionConfig`'s). None when the run has one
        view (no source to check against)."""
        config = config or FusionConfig()
        sources = self.source_views(view_id, config.num_sources)
        if not sources:
            return None
        key = (view_id, len(sources))
        if key not in self._sources:
            views = [self.view(v) for v in sources]
            self._sources[key] = (
                pad_source_depths(torch.from_numpy(np.stack([v.depth for v in views]).astype(np.float32))),
                torch.from_numpy(np.stack([v.intrinsic for v in views])),
                torch.from_numpy(np.stack([v.extrinsic for v in views])))
            while len(self._sources) > 2:  # ten padded depth maps each (42 MB at 1152×864)
                self._sources.popitem(last=False)
        self._sources.move_to_end(key)
        padded, src_k, src_e = self._sources[key]
        view = self.view(view_id)
        levels = tuple(dataclasses.replace(level, min_views=min(level.min_views, len(sources)))
                       for level in config.resolved_levels())
        mask, _ = check_view(torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32)),
                             torch.from_numpy(np.ascontiguousarray(view.confidence)), torch.from_numpy(view.intrinsic),
                             torch.from_numpy(view.extrinsic), padded, src_k, src_e, levels, min_confidence)
        return mask.numpy()
