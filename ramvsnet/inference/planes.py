"""Hypothesis-plane counts at inference: ``infer --planes N1,N2,N3`` and the default derived from the weights.

Stage 1 spans the view's whole depth range with N₁ planes. What the network learns to compare is the step
between neighbouring planes *in pixels*: the distance the reference pixel's match moves along the epipolar line in
a source view from one plane to the next. That step grows with the depth range, the baseline and the image size
(the focal length in pixels), so weights trained on 256×320 renders and run with the same N₁ on a 1152×864 DTU
scan see planes several pixels apart where they learnt a fraction of a pixel, and stage 1 misses the surface (a
held-out real scene: 96 instead of 32 stage-1 planes halved the median error with the same weights).

The default therefore keeps the stage-1 **epipolar step** the weights were trained at. For one view,

    L = |π_src(X(d_max)) − π_src(X(d_min))|   (pixels)

is the length of the epipolar segment that the reference view's central pixel sweeps in its best source view
(pair.txt's first) as its depth goes from depth_min to depth_max. Training records in the card
(``trained_relative_spacing``) the median over the training views of ρ_px = L · z / (N₁ − 1), L measured at the
rendered resolution and z = √max_zoom the median zoom of the scale augmentation (zoom is drawn log-uniformly in
[1, max_zoom]); at inference, with L̃ the median of L over the scene's views at the run's resolution,

    N₁ = clamp(ceil(L̃ / ρ_px) + 1, N₁_trained, MAX_PLANES),

and N₂, N₃ as trained: their spacing follows N₁ through the base interval, so stages 2 and 3 keep their trained
pixel steps too. Weights whose card lacks ρ_px (older cards) keep their trained counts. The card also keeps the
depth-relative spacing (median of (d_max − d_min) / ((N₁ − 1) · d_mid)) for reference.

Where the rule asks for more than :data:`MAX_PLANES` (DTU's geometry at 1152×864 and above with the shipped
weights), N₁ is cut to the cap and ``infer`` warns once, naming the ``--max-size`` at which the trained step fits
(:func:`longest_side_for_planes`). ``python -m bench.plane_counts`` measures the rule against the trained count on
DTU's geometry (bench/RESULTS.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ramvsnet.errors import InputError

__all__ = ["MAX_PLANES", "MIN_PLANES", "default_planes", "epipolar_length_px", "longest_side_for_planes",
           "parse_planes", "relative_range", "scene_epipolar_lengths", "stage1_planes_needed",
           "training_relative_spacing"]

#: Bounds on the planes of any stage at inference.
MIN_PLANES = 2
MAX_PLANES = 256


def parse_planes(text: str, source: str = "--planes") -> tuple[int, int, int]:
    """``"N1,N2,N3"`` → three plane counts, each an integer in [MIN_PLANES, MAX_PLANES]; InputError otherwise."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3:
        raise InputError(source, "", f"needs three comma-separated plane counts (e.g. 64,32,8), got {text!r}")
    counts = []
    for part in parts:
        if not part.isdigit():
            raise InputError(source, "", f"plane counts must be positive integers, got {text!r}")
        value = int(part)
        if not MIN_PLANES <= value <= MAX_PLANES:
            raise InputError(source, "", f"each stage needs {MIN_PLANES} to {MAX_PLANES} planes, got {value}")
        counts.append(value)
    return counts[0], counts[1], counts[2]


def relative_range(depth_min: float, depth_max: float) -> float:
    """(depth_max − depth_min) / depth_mid of one view, dimensionless."""
    mid = 0.5 * (depth_min + depth_max)
    return (depth_max - depth_min) / mid


def epipolar_length_px(ref_intrinsic: np.ndarray, ref_extrinsic: np.ndarray, src_intrinsic: np.ndarray,
                       src_extrinsic: np.ndarray, depth_min: float, depth_max: float,
                       pixel: tuple[float, float] | None = None) -> float:
    """Pixels the reference ``pixel`` (default: the principal point) moves in the source view between
    ``depth_min`` and ``depth_max`` (3×3 intrinsics, 4×4 world→camera extrinsics); 0 when a point is behind it."""
    k_ref = np.asarray(ref_intrinsic, dtype=np.float64)
    u, v = (k_ref[0, 2], k_ref[1, 2]) if pixel is None else pixel
    ray = np.linalg.solve(k_ref, np.array([u, v, 1.0]))
    ends = []
    for depth in (depth_min, depth_max):
        cam = ray * depth
        e_ref = np.asarray(ref_extrinsic, dtype=np.float64)
        world = e_ref[:3, :3].T @ (cam - e_ref[:3, 3])
        e_src = np.asarray(src_extrinsic, dtype=np.float64)
        src = e_src[:3, :3] @ world + e_src[:3, 3]
        if src[2] <= 1e-9:
            return 0.0
        pix = np.asarray(src_intrinsic, dtype=np.float64) @ src
        ends.append(pix[:2] / pix[2])
    return float(np.linalg.norm(ends[1] - ends[0]))


def scene_epipolar_lengths(scene: Any, scale: float = 1.0) -> list[float]:
    """L (pixels) of every view of a :class:`ramvsnet.data.scene_folder.SceneFolder` with a source, with the
    intrinsics scaled by ``scale`` (the run's resize; the half-pixel shift does not change lengths)."""
    lengths = []
    for view_id, view in scene.views.items():
        sources = scene.pairs.get(view_id)
        if not sources:
            continue
        src = scene.views[sources[0][0]]
        lo, hi = view.cam.depth_range
        length = epipolar_length_px(view.cam.intrinsic, view.cam.extrinsic, src.cam.intrinsic, src.cam.extrinsic,
                                    lo, hi)
        if length > 0:
            lengths.append(length * scale)
    return lengths


def training_relative_spacing(data: Iterable[Path], stage1_planes: int, max_zoom: float = 1.0
                              ) -> dict[str, float] | None:
    """ρ_px and the depth-relative spacing of the training views (module docstring); None without cams."""
    from ramvsnet.training.data_order import load_training_scenes

    try:
        scenes = load_training_scenes([Path(p) for p in data])
    except InputError:
        return None
    ratios = [relative_range(*view.cam.depth_range) for scene in scenes for view in scene.views.values()]
    lengths = [length for scene in scenes for length in scene_epipolar_lengths(scene)]
    if not ratios:
        return None
    rho = np.asarray(ratios, dtype=np.float64) / (stage1_planes - 1)
    out = {"median": float(np.median(rho)), "p5": float(np.percentile(rho, 5)),
           "p95": float(np.percentile(rho, 95)), "stage1_planes": float(stage1_planes), "views": float(len(rho))}
    if lengths:
        zoom = math.sqrt(max(1.0, float(max_zoom)))
        px = np.asarray(lengths, dtype=np.float64) * zoom / (stage1_planes - 1)
        out.update({"epipolar_px_median": float(np.median(px)), "epipolar_px_p5": float(np.percentile(px, 5)),
                    "epipolar_px_p95": float(np.percentile(px, 95)), "median_zoom": zoom})
    return out


def stage1_planes_needed(card: dict[str, Any], epipolar_lengths: Sequence[float]) -> int | None:
    """N₁ = ceil(L̃ / ρ_px) + 1 before the bounds (module docstring); None where the card has no ρ_px or no view
    has a length.

    Args:
        card: the weights' card (``trained_relative_spacing.epipolar_px_median``).
        epipolar_lengths: L of the scene's views at the run's resolution, pixels (:func:`scene_epipolar_lengths`).
    """
    record = card.get("trained_relative_spacing") if isinstance(card, dict) else None
    rho = record.get("epipolar_px_median") if isinstance(record, dict) else None
    lengths = [float(x) for x in epipolar_lengths if x > 0 and math.isfinite(x)]
    if not isinstance(rho, (int, float)) or not rho > 0 or not lengths:
        return None
    return math.ceil(float(np.median(lengths)) / float(rho) - 1e-9) + 1


def default_planes(trained: Sequence[int], card: dict[str, Any], epipolar_lengths: Sequence[float]
                   ) -> tuple[int, int, int]:
    """Plane counts for a scene: trained N₂, N₃; N₁ keeping the trained stage-1 epipolar step (module docstring).

    Args:
        trained: the weights' ``ModelConfig.num_hypotheses``.
        card: the weights' card (``trained_relative_spacing.epipolar_px_median`` is used when present).
        epipolar_lengths: L of the scene's views at the run's resolution, pixels (:func:`scene_epipolar_lengths`).
    """
    n1, n2, n3 = (int(n) for n in trained)
    needed = stage1_planes_needed(card, epipolar_lengths)
    if needed is None:
        return n1, n2, n3
    return min(MAX_PLANES, max(n1, needed)), n2, n3


def longest_side_for_planes(longest_side: int, needed: int, planes: int = MAX_PLANES) -> int:
    """The longest image side (pixels) at which a run that needs ``needed`` stage-1 planes at ``longest_side``
    needs at most ``planes``: L grows with the image size, so N₁ − 1 does too. ``longest_side`` itself when it
    already fits."""
    if needed <= planes:
        return int(longest_side)
    return max(1, math.floor(longest_side * (planes - 1) / (needed - 1)))
