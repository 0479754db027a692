"""MVSNet's view-selection score and the pair.txt it gives.

For views i, j and a sparse set of 3D points p seen by both, with triangulation angle
θ_ij(p) = ∠(c_i − p, c_j − p) in degrees (c = camera centres)::

    score(i, j) = Σ_p G(θ_ij(p)),   G(θ) = exp(−(θ − θ0)² / (2σ1²)) if θ ≤ θ0 else exp(−(θ − θ0)² / (2σ2²))

with θ0 = 5°, σ1 = 1, σ2 = 10 (MVSNet, Yao et al. 2018). Each view lists its top 10 sources, best first.
A point "is seen" by a view when it projects inside the image and agrees with that view's GT depth at the
nearest pixel (relative difference ≤ ``rel_tol``).
"""

from __future__ import annotations

import numpy as np

from ramvsnet.io.pair_file import PairFile
from ramvsnet.synth.affine import apply_linear, apply_rigid

__all__ = ["point_visibility", "select_sources", "view_selection_scores"]


def point_visibility(points: np.ndarray, depths: np.ndarray, extrinsics: np.ndarray, intrinsics: np.ndarray,
                     rel_tol: float = 0.01) -> np.ndarray:
    """Which views see which points, by a depth test against the views' GT depth maps.

    Args:
        points: (P, 3) world points, scene units.
        depths: (V, H, W) GT depth per view; 0 or non-finite = no GT.
        extrinsics: (V, 4, 4) world→camera.
        intrinsics: (V, 3, 3).
        rel_tol: |z − depth| ≤ rel_tol · depth counts as the same surface.

    Returns:
        (V, P) bool.
    """
    views, height, width = depths.shape
    out = np.zeros((views, len(points)), dtype=bool)
    pts = np.asarray(points, dtype=np.float64)
    for v in range(views):  # a loop over views, each vectorised over all points (V × P memory avoided)
        cam = apply_rigid(extrinsics[v], pts)
        z = cam[:, 2]
        front = z > 1e-6
        pix = apply_linear(intrinsics[v], cam)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.rint(np.where(front, pix[:, 0] / np.where(front, z, 1.0), -1.0))
            w = np.rint(np.where(front, pix[:, 1] / np.where(front, z, 1.0), -1.0))
        inside = front & (u >= 0) & (u < width) & (w >= 0) & (w < height)
        idx = np.nonzero(inside)[0]
        d = depths[v][w[idx].astype(np.int64), u[idx].astype(np.int64)]
        ok = np.isfinite(d) & (d > 0) & (np.abs(z[idx] - d) <= rel_tol * d)
        out[v, idx[ok]] = True
    return out


def view_selection_scores(points: np.ndarray, visibility: np.ndarray, centres: np.ndarray, theta0: float = 5.0,
                          sigma1: float = 1.0, sigma2: float = 10.0) -> np.ndarray:
    """MVSNet pair scores.

    Args:
        points: (P, 3) sparse world points.
        visibility: (V, P) bool, from :func:`point_visibility`.
        centres: (V, 3) camera centres.
        theta0, sigma1, sigma2: the piecewise Gaussian's peak (degrees) and widths below / above it.

    Returns:
        (V, V) float64 symmetric scores, zero diagonal.
    """
    rays = centres[:, None, :] - points[None, :, :]  # (V, P, 3)
    rays /= np.maximum(np.linalg.norm(rays, axis=-1, keepdims=True), 1e-12)
    views = len(centres)
    scores = np.zeros((views, views))
    for i in range(views):  # a loop over reference views keeps memory at V × P
        cos = np.clip(np.einsum("pc,vpc->vp", rays[i], rays), -1.0, 1.0)
        theta = np.rad2deg(np.arccos(cos))
        sigma = np.where(theta <= theta0, sigma1, sigma2)
        gauss = np.exp(-((theta - theta0) ** 2) / (2.0 * sigma**2))
        scores[i] = np.sum(gauss * (visibility[i][None, :] & visibility), axis=1)
    np.fill_diagonal(scores, 0.0)
    return scores


def select_sources(scores: np.ndarray, count: int = 10, view_ids: np.ndarray | None = None) -> PairFile:
    """Top-``count`` sources per view by score (ties broken by the lower id), best first.

    Args:
        scores: (V, V) from :func:`view_selection_scores`.
        count: sources per view (at most V − 1 are listed).
        view_ids: (V,) ids to write (default 0..V−1).

    Returns:
        :data:`ramvsnet.io.pair_file.PairFile`.
    """
    views = scores.shape[0]
    ids = np.arange(views) if view_ids is None else np.asarray(view_ids)
    k = min(count, views - 1)
    pairs: PairFile = {}
    for i in range(views):
        others = np.array([j for j in range(views) if j != i], dtype=np.int64)
        order = others[np.lexsort((others, -scores[i, others]))][:k]
        pairs[int(ids[i])] = [(int(ids[j]), float(scores[i, j])) for j in order]
    return pairs
