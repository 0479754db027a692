"""Region masks of a rendered view: depth boundaries and textureless surfaces.

The regions, their ids, colours and the overlap rule are those of :mod:`ramvsnet.regions`; this module computes
the two masks a synthetic scene stores (``regions/<id>_boundary.png``, ``regions/<id>_textureless.png``). The
textureless mask leaves out every boundary pixel, so the written masks never overlap (the vocabulary's rule,
boundary wins, then changes nothing).

- **Boundary**: pixels within ``radius`` (default 2) pixels of a depth discontinuity. A discontinuity lies between
  4-neighbours whose GT depths differ by more than ``rel_jump`` (default 2 %) of the nearer one, or of which one
  has GT and the other not (silhouettes against the background). Both sides are marked.
- **Textureless**: pixels whose surface has a constant albedo (a textureless material) and whose whole
  (2·radius + 1)² neighbourhood sees that same material, with no depth discontinuity and no shading crease
  (neighbouring normals more than ``crease_deg`` apart, e.g. a box edge) within ``radius``: the image there
  varies only with smooth shading and sensor noise, so its gradient is near zero.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["boundary_mask", "depth_discontinuities", "shading_creases", "textureless_mask"]


def _pair_edges(bad_h: np.ndarray, bad_v: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Mark both pixels of every flagged horizontal (H, W−1) and vertical (H−1, W) neighbour pair."""
    out = np.zeros(shape, dtype=bool)
    out[:, :-1] |= bad_h
    out[:, 1:] |= bad_h
    out[:-1, :] |= bad_v
    out[1:, :] |= bad_v
    return out


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    if radius <= 0:
        return mask
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), dtype=np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel) > 0


def depth_discontinuities(depth: np.ndarray, rel_jump: float = 0.02) -> np.ndarray:
    """Pixels on either side of a depth jump.

    Args:
        depth: (H, W) GT depth; 0 or non-finite = no GT.
        rel_jump: relative jump |d1 − d2| / min(d1, d2) above which neighbours are discontinuous.

    Returns:
        (H, W) bool.
    """
    valid = np.isfinite(depth) & (depth > 0)
    d = np.where(valid, depth, 0.0)

    def bad(a: np.ndarray, b: np.ndarray, va: np.ndarray, vb: np.ndarray) -> np.ndarray:
        both = va & vb
        jump = np.abs(a - b) > rel_jump * np.minimum(a, b)
        return (va != vb) | (both & jump)

    return _pair_edges(bad(d[:, :-1], d[:, 1:], valid[:, :-1], valid[:, 1:]),
                       bad(d[:-1], d[1:], valid[:-1], valid[1:]), depth.shape)


def boundary_mask(depth: np.ndarray, rel_jump: float = 0.02, radius: int = 2) -> np.ndarray:
    """(H, W) bool: within ``radius`` pixels (square window) of :func:`depth_discontinuities`."""
    return _dilate(depth_discontinuities(depth, rel_jump), radius)


def shading_creases(normals: np.ndarray, valid: np.ndarray, crease_deg: float = 10.0) -> np.ndarray:
    """Pixels on either side of a normal discontinuity (angle between 4-neighbours' normals > ``crease_deg``).

    Args:
        normals: (H, W, 3) unit shading normals (anything where ``valid`` is False).
        valid: (H, W) bool.

    Returns:
        (H, W) bool.
    """
    cos_max = np.cos(np.deg2rad(crease_deg))
    dot_h = np.sum(normals[:, :-1] * normals[:, 1:], axis=-1)
    dot_v = np.sum(normals[:-1] * normals[1:], axis=-1)
    bad_h = (dot_h < cos_max) & valid[:, :-1] & valid[:, 1:]
    bad_v = (dot_v < cos_max) & valid[:-1] & valid[1:]
    return _pair_edges(bad_h, bad_v, valid.shape)


def textureless_mask(material: np.ndarray, textureless: np.ndarray, boundary: np.ndarray,
                     creases: np.ndarray, radius: int = 2) -> np.ndarray:
    """Constant-albedo pixels away from material changes, depth boundaries and shading creases.

    Args:
        material: (H, W) int material id per pixel, −1 = background.
        textureless: (M,) bool, True for constant-albedo materials.
        boundary: (H, W) bool depth-boundary mask (already dilated).
        creases: (H, W) bool :func:`shading_creases` (dilated here by ``radius``).
        radius: half size of the neighbourhood that must be uniform.

    Returns:
        (H, W) bool, False wherever ``boundary`` is True.
    """
    ids = material.astype(np.float32)
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), dtype=np.uint8)
    uniform = cv2.erode(ids, kernel, borderType=cv2.BORDER_REPLICATE) == cv2.dilate(
        ids, kernel, borderType=cv2.BORDER_REPLICATE)
    flat = np.zeros(material.shape, dtype=bool)
    hit = material >= 0
    flat[hit] = np.asarray(textureless, dtype=bool)[material[hit]]
    return flat & uniform & ~boundary & ~_dilate(creases, radius)
