"""``infer --upscale F --upscale-at edges``: the enlarged forward's maps only at the plain forward's depth edges.

The enlarged forward (``--upscale``) thins each stage's boundary halo, a few of its cells wide, F times on the
run's pixels, but on plain surfaces it loses: each receptive field spans F times less texture (bench/RESULTS.md,
twenty-fourth session: textureless AbsRel +39 to +559 % from 256×320 up). Here both forwards run; a pixel takes the
enlarged forward's depth, confidence and kept mass where the plain forward's depth map has an edge near it, and the
plain forward's everywhere else.

An edge is a relative depth step: the largest minus the smallest depth in the pixel's 3×3 neighbourhood, over its
own depth, above :data:`EDGE_STEP` (2 %); the mask is then widened by :data:`EDGE_DILATION` pixels (a square), so it
covers the halo on both sides of the step. Both parameters were set before any set was scored.

Stage volumes merge the same way, on each stage's grid (the mask at every stride-th pixel,
:func:`ramvsnet.geometry.stage_grid.to_stage_grid`), for every stage after the first: their plane counts are the
same in both forwards (the trained N₂, N₃ or ``--planes``), and θ-fusion is per pixel, so the merged last stage
re-fuses to exactly the merged depth. Stage 1 stays the plain forward's: the enlarged forward's default N₁ keeps
the trained epipolar step on twice the pixels and is larger, so the two stage-1 volumes do not share planes.

Pure numpy and OpenCV functions of (H, W) float32 maps on the run's pixel grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ramvsnet.geometry.stage_grid import stage_stride, to_stage_grid
from ramvsnet.inference.run_folder import StageVolumes

__all__ = ["EDGE_DILATION", "EDGE_STEP", "RunMaps", "depth_edges", "merge_at_edges", "merge_volumes_at_edges"]

#: The relative depth step in a 3×3 neighbourhood, (max − min) / depth, above which a pixel is on an edge.
EDGE_STEP = 0.02
#: Pixels the edge mask is widened by on each side (a (2r + 1)² square).
EDGE_DILATION = 2


@dataclass(frozen=True)
class RunMaps:
    """One reference view's final maps on the run's (H, W) grid.

    Attributes:
        depth: (H, W) float32 depth, scene units.
        confidence: (H, W) float32 in [0, 1].
        kept_mass: (H, W) float32 probability the θ-kept planes hold, or None (a model without a distance branch).
    """

    depth: np.ndarray
    confidence: np.ndarray
    kept_mass: np.ndarray | None


def depth_edges(depth: np.ndarray, step: float = EDGE_STEP, dilation: int = EDGE_DILATION) -> np.ndarray:
    """(H, W) bool: pixels within ``dilation`` pixels (a square) of one whose 3×3 neighbourhood spans more than
    ``step`` of its own depth. Pixels with no valid depth (≤ 0 or not finite) are never edges themselves, and do
    not make their neighbours edges."""
    depth = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    kernel = np.ones((3, 3), np.uint8)
    high = cv2.dilate(np.where(valid, depth, -np.inf).astype(np.float32), kernel, borderType=cv2.BORDER_REPLICATE)
    low = cv2.erode(np.where(valid, depth, np.inf).astype(np.float32), kernel, borderType=cv2.BORDER_REPLICATE)
    with np.errstate(invalid="ignore", over="ignore"):
        edge = valid & ((high - low) > step * np.where(valid, depth, 1.0))
    if dilation > 0 and edge.any():
        square = np.ones((2 * dilation + 1, 2 * dilation + 1), np.uint8)
        edge = cv2.dilate(edge.astype(np.uint8), square, borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    return edge


def merge_at_edges(plain: RunMaps, enlarged: RunMaps, edges: np.ndarray | None = None) -> RunMaps:
    """``enlarged``'s maps where ``edges`` (default :func:`depth_edges` of ``plain.depth``), ``plain``'s elsewhere;
    both on the same (H, W) grid."""
    if plain.depth.shape != enlarged.depth.shape:
        raise ValueError(f"maps differ in size: {plain.depth.shape} and {enlarged.depth.shape}")
    mask = depth_edges(plain.depth) if edges is None else edges
    kept = None
    if plain.kept_mass is not None and enlarged.kept_mass is not None:
        kept = np.where(mask, enlarged.kept_mass, plain.kept_mass).astype(np.float32)
    return RunMaps(depth=np.where(mask, enlarged.depth, plain.depth).astype(np.float32),
                   confidence=np.where(mask, enlarged.confidence, plain.confidence).astype(np.float32),
                   kept_mass=kept)


def merge_volumes_at_edges(plain: list[StageVolumes], enlarged: list[StageVolumes], edges: np.ndarray
                           ) -> list[StageVolumes]:
    """The stage volumes of a merged view: stage 1 ``plain``'s, every later stage ``enlarged``'s at the pixels of
    its grid that ``edges`` (H, W) marks and ``plain``'s elsewhere. Both lists are on the run's stage grids
    (D_s, H_s, W_s); a later stage whose plane counts differ raises ValueError."""
    merged = [plain[0]]
    for index, (low, high) in enumerate(zip(plain[1:], enlarged[1:]), start=2):
        if low.prob.shape != high.prob.shape:
            raise ValueError(f"stage {index} volumes differ: {low.prob.shape} and {high.prob.shape}")
        mask = to_stage_grid(edges, stage_stride(edges.shape, low.prob.shape))[None]
        sdf = None if low.sdf is None or high.sdf is None else np.where(mask, high.sdf, low.sdf)
        merged.append(StageVolumes(prob=np.where(mask, high.prob, low.prob), sdf=sdf,
                                   hypotheses=np.where(mask, high.hypotheses, low.hypotheses)))
    return merged
