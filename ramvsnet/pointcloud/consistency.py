"""Forward-backward reprojection of a reference depth map through its source views, batched over sources.

For every selected reference pixel p with depth D_r(p): lift it to 3D, project into source s (pixel q, bilinear
sample of the source depth D_s(q)), lift that source point and project it back into the reference. The round trip
gives

- the reprojection error ‖p' − p‖ in reference pixels,
- the relative depth difference |z' − D_r(p)| / D_r(p),
- the reprojected depth z' (the source's opinion of the reference depth, averaged by fusion).

Speed (this runs 49 × 10 times per scene): all camera algebra is folded into per-source 3×3 matrices once
(K_s R_rs K_r⁻¹ with the ``grid_sample`` normalisation folded in, and its way back), so the per-pixel work is two
batched matrix products, one single-channel bilinear sample and a few element-wise operations. Source pixels
without depth, and a one-pixel frame around each source image, hold a large negative depth, so any bilinear sample
touching them (or falling outside the image) comes out ≤ 0 and is rejected without separate masks.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from ramvsnet.geometry.warping import plane_sweep_matrices

__all__ = ["Reprojection", "pad_source_depths", "reproject_through_sources"]

_EPS = 1e-6
_NO_DEPTH = -1.0e10


@dataclass(frozen=True)
class Reprojection:
    """Round-trip results for M selected reference pixels and S source views.

    Attributes:
        pixels: (M,) int64 flat indices v·W + u of the selected reference pixels.
        valid: (S, M) bool, the round trip exists (see :func:`reproject_through_sources`).
        error_px: (S, M) reprojection error in reference pixels (meaningless where not valid).
        rel_depth: (S, M) |z' − D_r| / D_r (meaningless where not valid).
        depth: (S, M) reprojected depth z' in the reference camera, scene units (meaningless where not valid).
    """

    pixels: Tensor
    valid: Tensor
    error_px: Tensor
    rel_depth: Tensor
    depth: Tensor


def pad_source_depths(depths: Tensor) -> Tensor:
    """(V, H, W) depths → (V, 1, H + 2, W + 2): a one-pixel frame, and every pixel without depth (≤ 0), set to
    a large negative depth, so that a bilinear sample touching either comes out ≤ 0."""
    marked = torch.where(depths > 0, depths, _NO_DEPTH)
    return F.pad(marked, (1, 1, 1, 1), value=_NO_DEPTH).unsqueeze(1)


def _pixel_transform(k_to: Tensor, e_to: Tensor, k_from: Tensor, e_from: Tensor) -> tuple[Tensor, Tensor]:
    """(…, 3, 3) M and (…, 3) b with  K_to · (E_to E_from⁻¹) · (d · K_from⁻¹ [u, v, 1]) = d · M [u, v, 1] + b: the
    plane sweep's two terms (:func:`~ramvsnet.geometry.warping.plane_sweep_matrices`) in float64."""
    m, b = plane_sweep_matrices(k_to, e_to, k_from, e_from, dtype=torch.float64)
    return m, b[..., 0]


def _normaliser(height: int, width: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    """(3, 3) N with [x_n, y_n, 1] = N [u', v', 1] for grid_sample (align_corners=True) on a (height, width) map."""
    return torch.tensor([[2.0 / (width - 1), 0.0, -1.0], [0.0, 2.0 / (height - 1), -1.0], [0.0, 0.0, 1.0]],
                        dtype=dtype, device=device)


def reproject_through_sources(ref_depth: Tensor, ref_k: Tensor, ref_e: Tensor, src_padded: Tensor, src_k: Tensor,
                              src_e: Tensor, pixels: Tensor | None = None) -> Reprojection:
    """Forward-backward reprojection of reference pixels through every source view.

    Args:
        ref_depth: (H, W) reference depth, scene units; ≤ 0 means no depth.
        ref_k: (3, 3) reference intrinsics for the (H, W) grid.
        ref_e: (4, 4) reference world→camera.
        src_padded: (S, 1, H_s + 2, W_s + 2) source depths prepared by :func:`pad_source_depths`.
        src_k: (S, 3, 3) source intrinsics; src_e: (S, 4, 4) source world→camera.
        pixels: (M,) flat indices of the reference pixels to check; None = every pixel with depth > 0.

    Returns:
        A :class:`Reprojection`. A round trip is invalid where the reference has no depth, the point lies behind
        the source camera or lands outside the source image, any of its 4 bilinear neighbours has no depth, or
        the source point lies behind the reference camera.

    Not differentiable: the (S, ·, M) intermediates are updated in place (a fresh output costs several times an
    in-place update on this kind of memory-bound work).
    """
    device = ref_depth.device
    compute = torch.float64 if ref_depth.dtype == torch.float64 else torch.float32
    h, w = ref_depth.shape
    s, hs, ws = src_padded.shape[0], src_padded.shape[2] - 2, src_padded.shape[3] - 2
    flat = ref_depth.reshape(-1).to(compute)
    if pixels is None:
        pixels = torch.nonzero(flat > 0)[:, 0]
    depth = flat[pixels]  # (M,)
    depth = torch.where(depth > 0, depth, 0.0)

    # Cameras, in float64, once per call. Source pixel coordinates are shifted by the 1-pixel frame.
    f64 = torch.float64
    ref_k, ref_e, src_k, src_e = (t.to(device=device, dtype=f64) for t in (ref_k, ref_e, src_k, src_e))
    frame = torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]], dtype=f64, device=device)
    to_norm = _normaliser(hs + 2, ws + 2, f64, device) @ frame  # source pixel → grid_sample coordinate
    m_fwd, b_fwd = _pixel_transform(src_k, src_e, ref_k, ref_e)  # (S, 3, 3), (S, 3)
    m_fwd, b_fwd = to_norm @ m_fwd, (to_norm @ b_fwd.unsqueeze(-1))[..., 0]
    m_bwd, b_bwd = _pixel_transform(ref_k, ref_e, src_k, src_e)
    m_bwd = m_bwd @ torch.linalg.inv(to_norm)  # takes grid_sample coordinates
    m_fwd, b_fwd, m_bwd, b_bwd = (t.to(compute) for t in (m_fwd, b_fwd, m_bwd, b_bwd))

    u_ref = (pixels % w).to(compute)
    v_ref = torch.div(pixels, w, rounding_mode="floor").to(compute)
    lifted = torch.stack([u_ref * depth, v_ref * depth, depth])  # (3, M) = d · [u, v, 1]
    pix = torch.baddbmm(b_fwd.unsqueeze(-1), m_fwd, lifted.expand(s, 3, -1))  # (S, 3, M)
    z_src = pix[:, 2]
    in_front = z_src > _EPS
    xy = pix[:, :2].div_(torch.where(in_front, z_src, 1.0).unsqueeze(1))  # (S, 2, M), in place (see below)
    d_src = F.grid_sample(src_padded.to(compute), xy.transpose(1, 2).unsqueeze(1), mode="bilinear",
                          padding_mode="zeros", align_corners=True)[:, 0, 0]  # (S, M)
    valid = in_front & (d_src > 0)

    back = torch.baddbmm(m_bwd[:, :, 2:], m_bwd[:, :, :2], xy)  # (S, 3, M) = M_bwd [x_n, y_n, 1]
    back.mul_(d_src.unsqueeze(1)).add_(b_bwd.unsqueeze(-1))
    z_ref = back[:, 2]
    valid &= z_ref > _EPS
    inv_z = torch.where(valid, z_ref, 1.0).reciprocal_()
    du = back[:, 0].mul_(inv_z).sub_(u_ref)
    dv = back[:, 1].mul_(inv_z).sub_(v_ref)
    error = du.mul_(du).addcmul_(dv, dv).sqrt_()
    inv_depth = torch.where(depth > 0, depth, 1.0).reciprocal_()
    rel = (z_ref * inv_depth).sub_(1.0).abs_()
    valid &= depth > 0
    return Reprojection(pixels=pixels, valid=valid, error_px=error, rel_depth=rel, depth=z_ref)
