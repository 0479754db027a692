"""Differentiable plane-sweep warping of source feature maps into the reference view.

For reference pixel (u, v) and hypothesis depth d, the reference-camera point ``d · K_ref⁻¹ [u, v, 1]ᵀ`` is
moved to the source camera (``R · p + t`` with ``[R | t] = E_src · E_ref⁻¹``) and projected with ``K_src``.
The ray direction does not depend on d, so ``a = K_src · R · K_ref⁻¹ [u, v, 1]ᵀ`` is computed once per
pixel and the source pixel is ``a · d + b`` dehomogenised, with ``b = K_src · t``: the homography
``H(d) = K_src (R + t nᵀ / d) K_ref⁻¹`` of the fronto-parallel plane at depth d, written per pixel.

Sampling convention (docs/ARCHITECTURE.md): ``grid_sample(align_corners=True, padding_mode="zeros")`` with
``x_n = 2u / (Ws − 1) − 1``, so a source point at integer (u, v) returns that feature pixel exactly.

Samplers: ``"torch"`` (``F.grid_sample``; differentiable, any device, exact bilinear weights) and ``"opencv"``
(``cv2.remap`` on the channels-last feature map; CPU float32 without autograd only). OpenCV's kernel is SIMD and
multi-threaded and 2–4× faster on this workload, but it quantises the bilinear weights to 1/32 pixel (its
``INTER_TAB_SIZE``), so values differ from ``grid_sample`` by at most the feature change over 1/64 pixel. Training
always uses ``"torch"``; ``"auto"`` picks ``"opencv"`` where it applies.

Masking: a hypothesis is valid when its source depth z > eps and its source pixel lies inside
``[0, Ws − 1] × [0, Hs − 1]`` (up to :data:`BORDER_TOLERANCE` pixels). Invalid hypotheses get features
exactly 0; in particular points behind the source camera are never sampled at the mirrored position that a
plain division by a negative z gives. ``convention="cascade-stereo"`` (imported alibaba/cascade-stereo weights)
replaces this sampling convention and the masking by the reference's own; see :func:`homography_warp`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import torch
import torch.nn.functional as F
from torch import Tensor

from ramvsnet.geometry.projection import pixel_grid, relative_transform

__all__ = ["BEHIND_EPS", "BORDER_TOLERANCE", "Sampler", "WarpResult", "homography_warp", "plane_sweep_matrices",
           "resolve_sampler", "source_pixel_coordinates"]

Sampler = Literal["auto", "torch", "opencv"]

#: A projection up to this many pixels outside the source image still counts as inside (it is clamped onto the
#: border), so round-off on an exact border pixel does not drop it.
BORDER_TOLERANCE = 1e-3

#: Source-camera depths z ≤ this count as behind the source camera (the default ``eps`` of the warp).
BEHIND_EPS = 1e-6


@dataclass
class WarpResult:
    """Source features resampled on the reference pixel grid at every hypothesis depth.

    Attributes:
        features: (B, C, D, H, W) in the source features' dtype; exactly 0 where ``valid`` is False.
        valid: (B, D, H, W) bool; True where the hypothesis point is in front of the source camera and
            projects inside the source feature map.
    """

    features: Tensor
    valid: Tensor


def _compute_dtype(*tensors: Tensor) -> torch.dtype:
    return torch.float64 if any(t.dtype == torch.float64 for t in tensors) else torch.float32


def plane_sweep_matrices(src_intrinsics: Tensor, src_extrinsics: Tensor, ref_intrinsics: Tensor,
                         ref_extrinsics: Tensor, dtype: torch.dtype | None = None) -> tuple[Tensor, Tensor]:
    """The per-pixel homography's two terms: M = K_src · R · K_ref⁻¹ (B, 3, 3) and o = K_src · t (B, 3, 1), with
    ``[R | t] = E_src · E_ref⁻¹``, so that the source pixel of reference pixel p at depth d is ``M p · d + o``
    dehomogenised. In ``dtype``; by default float32 (float64 if any input is)."""
    dtype = dtype or _compute_dtype(src_intrinsics, src_extrinsics, ref_intrinsics, ref_extrinsics)
    k_src = src_intrinsics.to(dtype)
    rel = relative_transform(ref_extrinsics.to(dtype), src_extrinsics.to(dtype))
    return k_src @ rel[:, :3, :3] @ torch.linalg.inv(ref_intrinsics.to(dtype)), k_src @ rel[:, :3, 3:4]


def source_pixel_coordinates(src_intrinsics: Tensor, src_extrinsics: Tensor, ref_intrinsics: Tensor,
                             ref_extrinsics: Tensor, depth_hypotheses: Tensor,
                             eps: float = BEHIND_EPS) -> tuple[Tensor, Tensor]:
    """Source-image pixel of every (reference pixel, hypothesis depth) pair.

    Args:
        src_intrinsics, ref_intrinsics: (B, 3, 3) intrinsics of the source / reference feature maps.
        src_extrinsics, ref_extrinsics: (B, 4, 4) world→camera.
        depth_hypotheses: (B, D, H, W) reference-camera depths, scene units.
        eps: source depths z ≤ eps count as behind the source camera.

    Returns:
        uv: (B, 2, D, H·W) source pixel coordinates (u = column, v = row), float32 (float64 if any input is).
            Where z ≤ eps the value is finite but meaningless (the division uses 1 instead of z).
        z: (B, D, H·W) source-camera depth of each hypothesis point.
    """
    b, d, h, w = depth_hypotheses.shape
    dtype = _compute_dtype(src_intrinsics, src_extrinsics, ref_intrinsics, ref_extrinsics, depth_hypotheses)
    homography, offset = plane_sweep_matrices(src_intrinsics, src_extrinsics, ref_intrinsics, ref_extrinsics, dtype)
    grid = pixel_grid(h, w, device=depth_hypotheses.device, dtype=dtype)
    rays = homography @ grid  # (B, 3, H·W): K_src · R · K_ref⁻¹ · [u, v, 1]ᵀ, once for all depths
    depth = depth_hypotheses.to(dtype).reshape(b, 1, d, h * w)
    pix = torch.addcmul(offset.unsqueeze(-1), rays.unsqueeze(2), depth)  # (B, 3, D, H·W)
    z = pix[:, 2]
    safe_z = torch.where(z > eps, z, 1.0)
    if torch.is_grad_enabled() and pix.requires_grad:
        return pix[:, :2] / safe_z.unsqueeze(1), z
    return pix[:, :2].div_(safe_z.unsqueeze(1)), z  # in place: no new (B, 2, D, H·W) array


def resolve_sampler(sampler: Sampler, features: Tensor) -> Literal["torch", "opencv"]:
    """The sampler ``homography_warp`` uses for ``features``: "opencv" only for CPU float32 without autograd."""
    eligible = (features.device.type == "cpu" and features.dtype == torch.float32
                and not (torch.is_grad_enabled() and features.requires_grad))
    if sampler == "opencv" and not eligible:
        raise ValueError("the opencv sampler needs CPU float32 features without autograd")
    return "opencv" if sampler == "opencv" or (sampler == "auto" and eligible) else "torch"


def _remap(src_features: Tensor, u: Tensor, v: Tensor, d: int, h: int, w: int) -> Tensor:
    """cv2.remap of (B, C, Hs, Ws) features at pixel coordinates u, v (B, D, H·W) → (B, C, D, H, W).

    The output is channels-last-3d (what the 3D U-Net wants); the input is made channels-last if it is not.
    """
    b, c = src_features.shape[:2]
    src = src_features.permute(0, 2, 3, 1).contiguous()  # (B, Hs, Ws, C): a view when already channels-last
    out = torch.empty((b, d, h, w, c), dtype=torch.float32)
    src_np, out_np = src.numpy(), out.numpy()
    u_np = u.reshape(b, d * h, w).contiguous().numpy()
    v_np = v.reshape(b, d * h, w).contiguous().numpy()
    for i in range(b):  # a loop over batch items; each call is multi-threaded inside OpenCV
        dst = out_np[i].reshape(d * h, w, c)
        result = cv2.remap(src_np[i], u_np[i], v_np[i], cv2.INTER_LINEAR, dst=dst,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if result.ctypes.data != dst.ctypes.data:  # OpenCV reallocates for odd layouts; keep the result
            dst[...] = result.reshape(dst.shape)
    return out.permute(0, 4, 1, 2, 3)


def homography_warp(src_features: Tensor, src_intrinsics: Tensor, src_extrinsics: Tensor,
                    ref_intrinsics: Tensor, ref_extrinsics: Tensor, depth_hypotheses: Tensor,
                    eps: float = BEHIND_EPS, sampler: Sampler = "torch", convention: str = "aligned") -> WarpResult:
    """Warp source features onto the reference pixel grid at each hypothesis depth (plane sweep).

    Views can be folded into B by the caller. Geometry is computed in float32 (float64 if any input is)
    even under autocast; sampling runs in ``src_features.dtype``. Gradients flow to ``src_features`` (and
    to the depths, unless the caller detaches them).

    Args:
        src_features: (B, C, Hs, Ws) source feature map.
        src_intrinsics: (B, 3, 3) intrinsics of the source feature map (already scaled for its stride).
        src_extrinsics: (B, 4, 4) world→source camera.
        ref_intrinsics: (B, 3, 3) intrinsics of the reference pixel grid (size H, W of ``depth_hypotheses``).
        ref_extrinsics: (B, 4, 4) world→reference camera.
        depth_hypotheses: (B, D, H, W) reference-camera depths, scene units.
        eps: source depths z ≤ eps count as behind the source camera.
        sampler: "torch" (grid_sample), "opencv" (cv2.remap, CPU float32 inference only) or "auto" (opencv where
            it applies); see the module docstring.
        convention: ``"aligned"`` (this module's convention) or ``"cascade-stereo"`` (alibaba/cascade-stereo's, for
            imported checkpoints: ``grid_sample(align_corners=False)`` with x = u / ((Ws − 1)/2) − 1, i.e. sampling
            at pixel u·Ws/(Ws − 1) − 0.5; no mask, so ``valid`` is all True, points outside read the zero padding
            and points behind the camera are sampled where the plain division puts them).

    Returns:
        :class:`WarpResult` with features (B, C, D, H, W) and valid (B, D, H, W).
    """
    if src_features.dim() != 4 or depth_hypotheses.dim() != 4:
        raise ValueError(f"expected src_features (B, C, Hs, Ws) and depth_hypotheses (B, D, H, W), got "
                         f"{tuple(src_features.shape)} and {tuple(depth_hypotheses.shape)}")
    b, c, hs, ws = src_features.shape
    _, d, h, w = depth_hypotheses.shape
    checks = (("src_intrinsics", src_intrinsics, (3, 3)), ("ref_intrinsics", ref_intrinsics, (3, 3)),
              ("src_extrinsics", src_extrinsics, (4, 4)), ("ref_extrinsics", ref_extrinsics, (4, 4)))
    for name, t, shape in checks:
        if tuple(t.shape) != (b, *shape):
            raise ValueError(f"{name} must be {(b, *shape)}, got {tuple(t.shape)}")
    if depth_hypotheses.shape[0] != b:
        raise ValueError(f"depth_hypotheses batch {depth_hypotheses.shape[0]} != src_features batch {b}")

    with torch.autocast(device_type=src_features.device.type, enabled=False):
        uv, z = source_pixel_coordinates(src_intrinsics, src_extrinsics, ref_intrinsics, ref_extrinsics,
                                         depth_hypotheses, eps)
        u, v = uv[:, 0], uv[:, 1]  # (B, D, H·W)
        if convention == "cascade-stereo":
            return _warp_cascade_stereo(src_features, u, v, z, eps, sampler, d, h, w)
        if convention != "aligned":
            raise ValueError(f"unknown warp convention {convention!r}")
        tol = BORDER_TOLERANCE
        valid = (z > eps) & (u >= -tol) & (u <= ws - 1 + tol) & (v >= -tol) & (v <= hs - 1 + tol)
        # Valid points are clamped onto the image (round-off at the border); invalid ones are sent two pixels
        # outside, where all four bilinear taps fall in the zero padding, so their features are exactly 0.
        if torch.is_grad_enabled() and uv.requires_grad:
            outside = torch.full_like(u, -2.0)
            u = torch.where(valid, u.clamp(0, ws - 1), outside)
            v = torch.where(valid, v.clamp(0, hs - 1), outside)
        else:  # the same values in place (uv is this call's own tensor): no new coordinate arrays
            invalid = valid.logical_not()
            u = u.clamp_(0, ws - 1).masked_fill_(invalid, -2.0)
            v = v.clamp_(0, hs - 1).masked_fill_(invalid, -2.0)
        if resolve_sampler(sampler, src_features) == "opencv":
            return WarpResult(features=_remap(src_features, u.float(), v.float(), d, h, w),
                              valid=valid.view(b, d, h, w))
        x_n = 2.0 * u / max(ws - 1, 1) - 1.0
        y_n = 2.0 * v / max(hs - 1, 1) - 1.0
        grid = torch.stack([x_n, y_n], dim=-1).reshape(b, d * h, w, 2).to(src_features.dtype)
        sampled = F.grid_sample(src_features, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return WarpResult(features=sampled.view(b, c, d, h, w), valid=valid.view(b, d, h, w))


def _warp_cascade_stereo(src_features: Tensor, u: Tensor, v: Tensor, z: Tensor, eps: float, sampler: Sampler,
                         d: int, h: int, w: int) -> WarpResult:
    """alibaba/cascade-stereo's sampling of source pixels u, v (B, D, H·W) (see :func:`homography_warp`)."""
    b, c, hs, ws = src_features.shape
    behind = z <= eps  # source_pixel_coordinates divided these by 1: divide by z as the reference does
    u = torch.where(behind, u / z, u)
    v = torch.where(behind, v / z, v)
    valid = torch.ones((b, d, h, w), dtype=torch.bool, device=src_features.device)
    if resolve_sampler(sampler, src_features) == "opencv":
        # The same pixel positions for a remap with zero border; beyond a pixel outside, every tap is padding.
        u_px = (u * (ws / max(ws - 1, 1)) - 0.5).nan_to_num(-2.0).clamp(-2.0, ws + 1.0)
        v_px = (v * (hs / max(hs - 1, 1)) - 0.5).nan_to_num(-2.0).clamp(-2.0, hs + 1.0)
        return WarpResult(features=_remap(src_features, u_px.float(), v_px.float(), d, h, w), valid=valid)
    x_n = u / ((ws - 1) / 2) - 1
    y_n = v / ((hs - 1) / 2) - 1
    grid = torch.stack([x_n, y_n], dim=-1).reshape(b, d * h, w, 2).to(src_features.dtype)
    sampled = F.grid_sample(src_features, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return WarpResult(features=sampled.view(b, c, d, h, w), valid=valid)
