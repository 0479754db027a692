"""Ground truth for the distance branch: the "sided distance" of every depth hypothesis to the GT surface.

A hypothesis of pixel (u, v) at depth d_i is the camera-frame point ``q = d_i · K⁻¹ [u, v, 1]ᵀ``.
Its sided distance is the Euclidean distance from q to the nearest ground-truth surface point, the
surface being sampled by the valid GT depth pixels back-projected to 3D, signed **positive in front of
the surface** (d_i < GT depth at the pixel) and **negative behind it** (docs/ARCHITECTURE.md).

Three implementations with one signature and one sign rule:

- :func:`sided_distance_patch` (the paper's method, used for training): the nearest point is searched
  only in the k×k patch of GT pixels around (u, v), O(n·k²).
- :func:`sided_distance_exact`: brute force over all valid GT points, O(n·H·W), the method the paper
  replaces; a reference for tests and the benchmark.
- :func:`sided_distance_kdtree`: the same exact answer through a scipy k-d tree (CPU).

All take depth maps at one resolution (a cascade stage's) with the intrinsics of that pixel grid;
distances are in scene units (DTU: millimetres). :func:`distance_to_target` turns them into the
tanh-range training target.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from ramvsnet.geometry.projection import backproject

__all__ = [
    "SidedDistance",
    "distance_to_target",
    "nearest_distance_bruteforce",
    "sided_distance_exact",
    "sided_distance_kdtree",
    "sided_distance_patch",
]

#: Elements of the largest (queries × points) block of the brute-force search (2^24 float64 = 128 MiB).
_CHUNK_ELEMENTS = 1 << 24


@dataclass
class SidedDistance:
    """Signed distances of hypothesis points to the GT surface.

    Attributes:
        distance: (B, D, H, W) signed Euclidean distance, scene units; + in front of the surface,
            − behind; 0 where not valid.
        valid: (B, D, H, W) bool, True where the pixel has GT depth (and its search region a valid GT point).
    """

    distance: Tensor
    valid: Tensor


def _check_inputs(depth_gt: Tensor, valid: Tensor, intrinsics: Tensor, hypotheses: Tensor) -> None:
    if depth_gt.dim() != 3:
        raise ValueError(f"depth_gt must be (B, H, W), got {tuple(depth_gt.shape)}")
    b, h, w = depth_gt.shape
    if valid.shape != depth_gt.shape:
        raise ValueError(f"valid {tuple(valid.shape)} must match depth_gt {tuple(depth_gt.shape)}")
    if intrinsics.shape != (b, 3, 3):
        raise ValueError(f"intrinsics must be ({b}, 3, 3), got {tuple(intrinsics.shape)}")
    if hypotheses.dim() != 4 or hypotheses.shape[0] != b or hypotheses.shape[2:] != (h, w):
        raise ValueError(f"hypotheses must be ({b}, D, {h}, {w}), got {tuple(hypotheses.shape)}")


def _work_dtype(hypotheses: Tensor) -> torch.dtype:
    """float32 or float64: half-precision hypotheses (autocast) are promoted, as are integers."""
    if not hypotheses.is_floating_point():
        return torch.float32
    return torch.promote_types(hypotheses.dtype, torch.float32)


def _unit_depth_rays(intrinsics: Tensor, height: int, width: int, dtype: torch.dtype) -> Tensor:
    """(B, 3, H, W) rays ``K⁻¹ [u, v, 1]ᵀ`` (z = 1): the point at depth d of pixel (u, v) is d·ray."""
    ones = torch.ones(intrinsics.shape[0], height, width, device=intrinsics.device, dtype=dtype)
    return backproject(ones, intrinsics.to(dtype))


def _apply_sign(unsigned: Tensor, hypotheses: Tensor, depth_gt: Tensor, valid: Tensor) -> SidedDistance:
    """Sign ``unsigned`` (B, D, H, W) by the centre pixel's GT depth; zero it where the pixel has no GT."""
    in_front = hypotheses < depth_gt.unsqueeze(1)
    signed = torch.where(in_front, unsigned, -unsigned)
    valid_volume = valid.unsqueeze(1).expand_as(hypotheses) & torch.isfinite(signed)
    return SidedDistance(torch.where(valid_volume, signed, torch.zeros_like(signed)), valid_volume)


def _patch_terms(points: Tensor, valid: Tensor, rays: Tensor, patch_size: int) -> tuple[Tensor, Tensor]:
    """Per pixel and patch neighbour j: along-ray depth t_j and squared off-ray distance e_j of P_j.

    With ray r of the centre pixel and a = ‖r‖², a query q = d·r has ``‖q − P_j‖² = a·(d − t_j)² + e_j`` where
    ``t_j = r·P_j / a`` and ``e_j = ‖r × P_j‖² / a``. This form avoids the cancellation of the plain expansion
    ``d²a − 2d r·P + ‖P‖²`` (terms of order depth², 10⁵ mm² on DTU, against float32's 7 digits), which would
    cost ~0.2 mm near the surface.

    Args:
        points: (B, 3, H, W) back-projected GT points.
        valid: (B, H, W) bool.
        rays: (B, 3, H, W) centre rays, z = 1.
        patch_size: odd k.

    Returns:
        t, e: (B, k², H, W), neighbour j = dy·k + dx at offset (dy − k//2, dx − k//2); e is +inf
        for neighbours that are invalid or outside the image (zero padding).
    """
    b, _, h, w = points.shape
    pad = patch_size // 2
    padded = F.pad(points, (pad, pad, pad, pad))
    padded_valid = F.pad(valid, (pad, pad, pad, pad))  # False outside the image
    inv_a = 1.0 / (rays * rays).sum(1)  # (B, H, W)
    t = points.new_empty(b, patch_size * patch_size, h, w)
    e = torch.empty_like(t)
    for j in range(patch_size * patch_size):  # k² shifted views of the padded map (not a loop over pixels)
        dy, dx = divmod(j, patch_size)
        neighbour = padded[:, :, dy:dy + h, dx:dx + w]
        torch.mul((rays * neighbour).sum(1), inv_a, out=t[:, j])
        cross = torch.linalg.cross(rays, neighbour, dim=1)
        off_ray = cross.square_().sum(1).mul_(inv_a)
        e[:, j] = off_ray.masked_fill_(~padded_valid[:, dy:dy + h, dx:dx + w], math.inf)
    return t, e


@torch.no_grad()
def sided_distance_patch(depth_gt: Tensor, valid: Tensor, intrinsics: Tensor, hypotheses: Tensor,
                         patch_size: int = 5, chunk_planes: int | None = None) -> SidedDistance:
    """Sided distance, nearest GT point searched in the k×k patch around each pixel (the paper).

    Per pixel, the k² neighbours' along-ray depth t_j and off-ray distance e_j are computed once (see
    :func:`_patch_terms`); then every plane's squared distance to neighbour j is
    ``(√a·d − √a·t_j)² + e_j`` and a running minimum over j gives the patch's nearest point.
    Cost O(D·H·W·k²), memory O(D·H·W + k²·H·W).

    Args:
        depth_gt: (B, H, W) GT depth, scene units (any value where not valid).
        valid: (B, H, W) bool, True where ``depth_gt`` is valid.
        intrinsics: (B, 3, 3) intrinsics of this H×W pixel grid.
        hypotheses: (B, D, H, W) hypothesis depths, scene units.
        patch_size: odd patch side k (the paper: 5). Neighbours outside the image count as invalid.
        chunk_planes: planes processed at once (None: all); bounds the three (B, D_c, H, W) work buffers. Only
            memory and speed depend on it, not the result.

    Returns:
        :class:`SidedDistance` with (B, D, H, W) distance and valid, float64 for float64 hypotheses,
        else float32.
        Valid where the centre pixel has GT (the centre is in its own patch, so the patch then has a
        valid point). Always ≥ the exact distance in magnitude, and equal to it wherever the exact
        nearest point lies inside the patch.
    """
    _check_inputs(depth_gt, valid, intrinsics, hypotheses)
    if patch_size < 1 or patch_size % 2 == 0:
        raise ValueError(f"patch_size must be a positive odd integer, got {patch_size}")
    b, d, h, w = hypotheses.shape
    dtype = _work_dtype(hypotheses)
    hyp = hypotheses.to(dtype)
    valid = valid.bool() & torch.isfinite(depth_gt) & (depth_gt > 0)
    gt = torch.where(valid, depth_gt.to(dtype), torch.zeros((), dtype=dtype, device=depth_gt.device))
    rays = _unit_depth_rays(intrinsics, h, w, dtype)
    t, e = _patch_terms(rays * gt.unsqueeze(1), valid, rays, patch_size)
    root_a = (rays * rays).sum(1, keepdim=True).sqrt_()  # (B, 1, H, W)
    t.mul_(root_a)
    chunk = d if chunk_planes is None else max(1, int(chunk_planes))
    unsigned = torch.empty_like(hyp)
    for start in range(0, d, chunk):  # plane chunks, to bound memory
        scaled = hyp[:, start:start + chunk] * root_a  # (B, D_c, H, W)
        best = torch.full_like(scaled, math.inf)
        diff = torch.empty_like(scaled)
        squared = torch.empty_like(scaled)
        for j in range(patch_size * patch_size):  # running minimum over the k² neighbours
            torch.sub(scaled, t[:, j:j + 1], out=diff)
            torch.addcmul(e[:, j:j + 1], diff, diff, out=squared)
            torch.minimum(best, squared, out=best)
        unsigned[:, start:start + chunk] = best.sqrt_()
    return _apply_sign(unsigned, hyp, gt, valid)


def nearest_distance_bruteforce(queries: Tensor, points: Tensor,
                                chunk_elements: int = _CHUNK_ELEMENTS) -> Tensor:
    """Distance from each query to its nearest point, by brute force (all pairs, chunked over queries).

    Computed in float64 as ``‖q‖² − 2 q·P + ‖P‖²`` (a matmul), whose cancellation is negligible in double.

    Args:
        queries: (M, 3).
        points: (N, 3), N ≥ 1.
        chunk_elements: the M_c × N distance block of one chunk has at most this many elements.

    Returns:
        (M,) float64 distances.
    """
    if points.shape[0] == 0:
        return torch.full((queries.shape[0],), math.inf, dtype=torch.float64, device=queries.device)
    q = queries.to(torch.float64)
    p = points.to(torch.float64)
    p_sq = (p * p).sum(1)
    out = torch.empty(q.shape[0], dtype=torch.float64, device=q.device)
    step = max(1, chunk_elements // p.shape[0])
    for start in range(0, q.shape[0], step):  # chunks of queries bound the (M_c, N) block
        block = q[start:start + step]
        sq = torch.addmm(p_sq.unsqueeze(0), block, p.T, alpha=-2.0)
        sq += (block * block).sum(1, keepdim=True)
        out[start:start + step] = sq.amin(1).clamp_min_(0.0).sqrt_()
    return out


def _exact_unsigned(depth_gt: Tensor, valid: Tensor, intrinsics: Tensor, hypotheses: Tensor,
                    nearest: Callable[[Tensor, Tensor], Tensor]) -> Tensor:
    """Unsigned exact distance (B, D, H, W) float64; ``nearest(queries (M, 3), points (N, 3)) -> (M,)``.

    Only pixels with GT are queried (others stay 0; they are masked out anyway).
    """
    b, d, h, w = hypotheses.shape
    rays = _unit_depth_rays(intrinsics, h, w, torch.float64)  # (B, 3, H, W)
    gt = torch.where(valid, depth_gt.to(torch.float64), torch.zeros((), dtype=torch.float64,
                                                                    device=depth_gt.device))
    points = rays * gt.unsqueeze(1)
    out = torch.zeros(b, d, h, w, dtype=torch.float64, device=hypotheses.device)
    for i in range(b):  # samples have different point sets
        mask = valid[i]
        if not bool(mask.any()):
            continue
        surface = points[i].permute(1, 2, 0)[mask]  # (N, 3)
        pixel_rays = rays[i].permute(1, 2, 0)[mask]  # (P, 3)
        depths = hypotheses[i].to(torch.float64)[:, mask]  # (D, P)
        queries = (depths.unsqueeze(-1) * pixel_rays.unsqueeze(0)).reshape(-1, 3)
        out[i][:, mask] = nearest(queries, surface).reshape(d, -1).to(out.dtype)
    return out


@torch.no_grad()
def sided_distance_exact(depth_gt: Tensor, valid: Tensor, intrinsics: Tensor, hypotheses: Tensor,
                         chunk_elements: int = _CHUNK_ELEMENTS) -> SidedDistance:
    """Sided distance to the global nearest valid GT point, by brute force over all of them (O(n·H·W)).

    Args:
        depth_gt, valid, intrinsics, hypotheses: as in :func:`sided_distance_patch`.
        chunk_elements: size bound of one (queries × points) distance block.

    Returns:
        :class:`SidedDistance` in float32 or float64 (as the patch search; computed in float64), same sign rule
        and validity as :func:`sided_distance_patch`.
    """
    _check_inputs(depth_gt, valid, intrinsics, hypotheses)
    valid = valid.bool() & torch.isfinite(depth_gt) & (depth_gt > 0)
    unsigned = _exact_unsigned(depth_gt, valid, intrinsics, hypotheses,
                               lambda q, p: nearest_distance_bruteforce(q, p, chunk_elements))
    dtype = _work_dtype(hypotheses)
    return _apply_sign(unsigned.to(dtype), hypotheses.to(dtype), depth_gt.to(dtype), valid)


def _kdtree_nearest(queries: Tensor, points: Tensor, workers: int) -> Tensor:
    from scipy.spatial import cKDTree  # scipy arrives with scikit-image; only this reference needs it

    tree = cKDTree(points.cpu().numpy())
    dist, _ = tree.query(queries.cpu().numpy(), k=1, workers=workers)
    return torch.from_numpy(dist).to(queries.device)


@torch.no_grad()
def sided_distance_kdtree(depth_gt: Tensor, valid: Tensor, intrinsics: Tensor, hypotheses: Tensor,
                          workers: int = 1) -> SidedDistance:
    """Exact sided distance through a scipy ``cKDTree`` over all valid GT points (runs on the CPU).

    Args:
        depth_gt, valid, intrinsics, hypotheses: as in :func:`sided_distance_patch`.
        workers: threads for the tree queries (scipy's ``workers``; −1 = all cores).

    Returns:
        :class:`SidedDistance`, equal to :func:`sided_distance_exact` up to rounding.
    """
    _check_inputs(depth_gt, valid, intrinsics, hypotheses)
    valid = valid.bool() & torch.isfinite(depth_gt) & (depth_gt > 0)
    unsigned = _exact_unsigned(depth_gt, valid, intrinsics, hypotheses,
                               lambda q, p: _kdtree_nearest(q, p, workers))
    dtype = _work_dtype(hypotheses)
    return _apply_sign(unsigned.to(dtype), hypotheses.to(dtype), depth_gt.to(dtype), valid)


def distance_to_target(distance: Tensor, scale: Tensor | float) -> Tensor:
    """The tanh-range target ``S* = tanh(distance / scale)`` in (−1, 1).

    Args:
        distance: (B, D, H, W) signed distance, scene units.
        scale: τ_s, scene units: a float or a (B,) tensor (one per sample), normally
            ``sdf_scale_planes`` × the stage's hypothesis spacing, so that θ = 0.1 ↔
            |distance| ≤ atanh(0.1)·τ_s ≈ 1.003 spacings at 10 planes.

    Returns:
        (B, D, H, W) target of the same dtype.
    """
    if isinstance(scale, Tensor) and scale.dim() == 1:
        scale = scale.to(distance.dtype).view(-1, *([1] * (distance.dim() - 1)))
    return torch.tanh(distance / scale)
