"""Pinhole camera geometry: pixel grids, back-projection, projection, rigid transforms, intrinsics.

Conventions (docs/ARCHITECTURE.md, "Conventions"):

- Pixel (u, v) is column u, row v, its centre at integer coordinates (OpenCV). Intrinsics K map camera
  points to these coordinates: ``[u, v, 1]ᵀ ∝ K · [x, y, z]ᵀ``.
- Extrinsics are 4×4 world→camera matrices ``[[R, t], [0, 1]]``; points are in scene units (DTU: millimetres).
  Depth is the camera z coordinate.
- All tensor functions are pure, batched over a leading B, device- and dtype-agnostic (float32 and float64).

:func:`depth_to_world` is the one back-projection of depth maps to world points: depth-map fusion, the mesh
step, the viewer's per-pixel rays and the tests all call it (or :func:`backproject` for camera-frame points).

The three intrinsics helpers (:func:`scale_intrinsics_for_stride`, :func:`scale_intrinsics_for_resize`,
:func:`crop_intrinsics`) accept a torch tensor or a numpy array of shape (..., 3, 3) and return the same
kind, so the data loaders (numpy) and the model (torch) share one implementation.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "OUTSIDE_UV",
    "backproject",
    "camera_to_world",
    "crop_intrinsics",
    "depth_to_world",
    "invert_rigid",
    "pixel_grid",
    "project",
    "relative_transform",
    "scale_intrinsics_for_resize",
    "scale_intrinsics_for_stride",
    "transform_points",
    "world_to_camera",
]

#: Pixel coordinate that :func:`project` returns for points at or behind the camera plane (z ≤ eps). It is
#: finite and far outside any image, so zero-padded sampling there returns 0; callers should still mask with
#: ``z > eps``.
OUTSIDE_UV = -1.0e6

ArrayT = TypeVar("ArrayT", Tensor, np.ndarray)


def pixel_grid(height: int, width: int, *, device: torch.device | str | None = None,
               dtype: torch.dtype = torch.float32) -> Tensor:
    """Homogeneous pixel centres of an image, row-major.

    Args:
        height, width: image size H, W in pixels.

    Returns:
        (3, H·W) tensor whose column ``v·W + u`` is ``(u, v, 1)``: u = column, v = row, integer coordinates.
    """
    v, u = torch.meshgrid(torch.arange(height, device=device, dtype=dtype),
                          torch.arange(width, device=device, dtype=dtype), indexing="ij")
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones(height * width, device=device, dtype=dtype)])


def backproject(depth: Tensor, intrinsics: Tensor) -> Tensor:
    """Lift a depth map to camera-frame 3D points.

    Args:
        depth: (B, H, W) camera z per pixel, scene units.
        intrinsics: (B, 3, 3) intrinsics K of the depth map's pixel grid.

    Returns:
        (B, 3, H, W) points ``depth · K⁻¹ [u, v, 1]ᵀ`` in the camera frame, scene units.
    """
    b, h, w = depth.shape
    grid = pixel_grid(h, w, device=depth.device, dtype=depth.dtype)
    rays = torch.linalg.inv(intrinsics.to(depth.dtype)) @ grid  # (B, 3, H·W), z = 1
    return (rays * depth.reshape(b, 1, h * w)).reshape(b, 3, h, w)


def depth_to_world(depth: Tensor, intrinsics: Tensor, extrinsics: Tensor) -> Tensor:
    """Lift depth maps to world-frame 3D points: :func:`backproject`, then :func:`camera_to_world`.

    Args:
        depth: (B, H, W) camera z per pixel, scene units (DTU: millimetres). Pixels without depth (0) give the
            camera centre; callers mask them (``depth > 0``) before or after.
        intrinsics: (B, 3, 3) intrinsics K of the depth maps' pixel grid (pixel centres at integer coordinates).
        extrinsics: (B, 4, 4) world→camera ``[[R, t], [0, 1]]``.

    Returns:
        (B, H, W, 3) world points ``Rᵀ (depth · K⁻¹ [u, v, 1]ᵀ − t)`` in depth's dtype and on its device, scene
        units; ``[b, v, u]`` is pixel (u = column, v = row), so ``points[depth > 0]`` is (N, 3) in row-major
        pixel order.
    """
    if depth.dim() != 3:
        raise ValueError(f"depth must be (B, H, W), got {tuple(depth.shape)}")
    b, h, w = depth.shape
    if intrinsics.shape != (b, 3, 3) or extrinsics.shape != (b, 4, 4):
        raise ValueError(f"intrinsics must be ({b}, 3, 3) and extrinsics ({b}, 4, 4), got "
                         f"{tuple(intrinsics.shape)} and {tuple(extrinsics.shape)}")
    cam = backproject(depth, intrinsics.to(device=depth.device)).reshape(b, 3, h * w)
    world = camera_to_world(cam, extrinsics.to(device=depth.device, dtype=depth.dtype))
    return world.transpose(1, 2).reshape(b, h, w, 3)


def transform_points(transform: Tensor, points: Tensor) -> Tensor:
    """Apply a 4×4 rigid (or affine) transform to 3D points.

    Args:
        transform: (B, 4, 4) ``[[R, t], [0, 1]]``.
        points: (B, 3, N).

    Returns:
        (B, 3, N) ``R · p + t``.
    """
    return transform[:, :3, :3] @ points + transform[:, :3, 3:4]


def invert_rigid(transform: Tensor) -> Tensor:
    """Inverse of rigid 4×4 transforms ``[[R, t], [0, 1]]`` as ``[[Rᵀ, −Rᵀt], [0, 1]]`` (exact for rotations).

    Args:
        transform: (..., 4, 4).

    Returns:
        (..., 4, 4).
    """
    rot_t = transform[..., :3, :3].transpose(-1, -2)
    out = torch.zeros_like(transform)
    out[..., :3, :3] = rot_t
    out[..., :3, 3:4] = -rot_t @ transform[..., :3, 3:4]
    out[..., 3, 3] = 1
    return out


def world_to_camera(points: Tensor, extrinsics: Tensor) -> Tensor:
    """World points (B, 3, N) to camera points (B, 3, N) with world→camera extrinsics (B, 4, 4)."""
    return transform_points(extrinsics, points)


def camera_to_world(points: Tensor, extrinsics: Tensor) -> Tensor:
    """Camera points (B, 3, N) to world points: ``Rᵀ (p − t)``; extrinsics (B, 4, 4) world→camera."""
    rot = extrinsics[:, :3, :3]
    return rot.transpose(-1, -2) @ (points - extrinsics[:, :3, 3:4])


def project(points_cam: Tensor, intrinsics: Tensor, eps: float = 1e-6) -> tuple[Tensor, Tensor]:
    """Project camera-frame points to pixel coordinates.

    Args:
        points_cam: (B, 3, N) points in the camera frame, scene units.
        intrinsics: (B, 3, 3).
        eps: points with z ≤ eps count as behind the camera.

    Returns:
        uv: (B, 2, N) pixel coordinates (u = column, v = row). Where z ≤ eps, uv is exactly
            :data:`OUTSIDE_UV` (finite, far outside any image, zero gradient): never inf/NaN and never the
            mirrored point that a plain division gives.
        z: (B, N) camera depth of each point (unchanged, so callers can build the mask ``z > eps``).
    """
    pix = intrinsics.to(points_cam.dtype) @ points_cam  # (B, 3, N)
    z = points_cam[:, 2]
    in_front = z > eps
    # Divide by a safe denominator so neither the forward nor the backward pass produces inf/NaN.
    denom = torch.where(in_front, pix[:, 2], torch.ones_like(pix[:, 2]))
    uv = pix[:, :2] / denom.unsqueeze(1)
    uv = torch.where(in_front.unsqueeze(1), uv, torch.full_like(uv, OUTSIDE_UV))
    return uv, z


def relative_transform(ref_extrinsics: Tensor, src_extrinsics: Tensor) -> Tensor:
    """Transform from the reference camera frame to the source camera frame.

    Args:
        ref_extrinsics, src_extrinsics: (B, 4, 4) world→camera.

    Returns:
        (B, 4, 4) ``E_src · E_ref⁻¹`` (rigid inverse): reference-camera points to source-camera points.
    """
    return src_extrinsics @ invert_rigid(ref_extrinsics)


def _copy(k: ArrayT) -> ArrayT:
    if isinstance(k, np.ndarray):
        out = k.astype(np.float64) if not np.issubdtype(k.dtype, np.floating) else k.copy()
        return out
    return k.clone() if k.is_floating_point() else k.to(torch.get_default_dtype())


def scale_intrinsics_for_stride(intrinsics: ArrayT, stride: float) -> ArrayT:
    """Intrinsics of a feature map made by strided convolutions: feature pixel j sits at input pixel stride·j.

    Args:
        intrinsics: (..., 3, 3) K of the input image (torch tensor or numpy array; not modified).
        stride: total stride s (4 for a 1/4 feature map).

    Returns:
        A copy with fx, fy, cx, cy (and skew) divided by s.
    """
    out = _copy(intrinsics)
    out[..., :2, :] = out[..., :2, :] / stride
    return out


def scale_intrinsics_for_resize(intrinsics: ArrayT, scale_x: float, scale_y: float) -> ArrayT:
    """Intrinsics after resizing an image by interpolation (cv2.resize, half-pixel centres).

    Pixel centres map as ``u' + 0.5 = sx · (u + 0.5)``, so ``fx' = sx·fx``, ``cx' = sx·(cx + 0.5) − 0.5``
    (same in y; skew scales with sx).

    Args:
        intrinsics: (..., 3, 3) (torch tensor or numpy array; not modified).
        scale_x, scale_y: new width / old width and new height / old height.

    Returns:
        The rescaled copy.
    """
    out = _copy(intrinsics)
    out[..., 0, 0] = out[..., 0, 0] * scale_x
    out[..., 0, 1] = out[..., 0, 1] * scale_x
    out[..., 0, 2] = scale_x * (out[..., 0, 2] + 0.5) - 0.5
    out[..., 1, 1] = out[..., 1, 1] * scale_y
    out[..., 1, 2] = scale_y * (out[..., 1, 2] + 0.5) - 0.5
    return out


def crop_intrinsics(intrinsics: ArrayT, x0: float, y0: float) -> ArrayT:
    """Intrinsics after cropping an image so that input pixel (x0, y0) becomes pixel (0, 0).

    Args:
        intrinsics: (..., 3, 3) (torch tensor or numpy array; not modified).
        x0, y0: left column and top row of the crop, pixels.

    Returns:
        A copy with ``cx −= x0``, ``cy −= y0``.
    """
    out = _copy(intrinsics)
    out[..., 0, 2] = out[..., 0, 2] - x0
    out[..., 1, 2] = out[..., 1, 2] - y0
    return out
