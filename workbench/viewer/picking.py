"""Click → pixel: intersect a viewer ray with the image plane of a camera frustum as viser draws it.

viser draws a frustum of vertical field of view ``fov`` and aspect ``aspect`` (width over height) in its own frame
(OpenCV axes: +x right, +y down, +z forward) with the image on the plane ``z = plane_depth``, centred on the optical
axis, spanning ``|x| ≤ aspect·tan(fov/2)·z`` and ``|y| ≤ tan(fov/2)·z``. The texture covers the pixels' outer edges,
so the left edge is u = −0.5 and the right edge u = W − 0.5 (pixel centres at integers, ARCHITECTURE.md).

With ``fov = 2·atan(H / (2 fy))`` and ``aspect = (W fy) / (H fx)`` (:func:`frustum_fov_aspect`) that mapping equals the
pinhole projection of K whenever the principal point is centred, cx = (W − 1)/2, cy = (H − 1)/2. For an off-centre
principal point the drawn image is shifted by (cx − (W−1)/2, cy − (H−1)/2) pixels from K's projection; picking
follows what is drawn, so the pixel returned is the one under the mouse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FrustumPlane", "frustum_fov_aspect", "frustum_plane_depth", "pixel_from_click"]


def frustum_fov_aspect(intrinsic: np.ndarray, size: tuple[int, int]) -> tuple[float, float]:
    """(vertical fov in radians, aspect = width/height of the image plane) of a camera with (3, 3) K, size (H, W)."""
    height, width = size
    fx, fy = float(intrinsic[0, 0]), float(intrinsic[1, 1])
    return 2.0 * math.atan(height / (2.0 * fy)), (width * fy) / (height * fx)


def frustum_plane_depth(fov: float, aspect: float, scale: float) -> float:
    """Depth, in the frustum's frame, of the plane viser draws the image on (viser's CameraFrustum geometry).

    viser normalises the frustum (x, y, z) = (aspect·tan(fov/2), tan(fov/2), 1) by the cube root of x·y·z/3 and
    multiplies by ``scale``; the image sits at the resulting z.
    """
    y = math.tan(fov / 2.0)
    volume_scale = (y * aspect * y / 3.0) ** (1.0 / 3.0)
    return scale / volume_scale


@dataclass(frozen=True)
class FrustumPlane:
    """Where a view's image is drawn in the world.

    Attributes:
        rotation: (3, 3) camera→world rotation (columns are the camera axes in world coordinates).
        position: (3,) camera centre in world coordinates, scene units.
        fov: vertical field of view, radians.
        aspect: width over height of the drawn image.
        plane_depth: depth of the image plane in the camera frame, scene units.
        size: (H, W) of the image in pixels.
    """

    rotation: np.ndarray
    position: np.ndarray
    fov: float
    aspect: float
    plane_depth: float
    size: tuple[int, int]


def pixel_from_click(ray_origin: np.ndarray, ray_direction: np.ndarray, plane: FrustumPlane
                     ) -> tuple[float, float] | None:
    """Pixel (u, v) of the drawn image hit by a viewer ray, or None when the ray misses the image.

    Args:
        ray_origin: (3,) world point the ray starts from (viser's viewer camera position), scene units.
        ray_direction: (3,) world direction (any length).
        plane: the frustum's image plane.

    Returns:
        (u, v) in pixels (u = column, v = row, centres at integers), within [−0.5, W − 0.5] × [−0.5, H − 0.5];
        None when the ray is parallel to the plane, hits it behind its origin, or outside the image.
    """
    rot = np.asarray(plane.rotation, dtype=np.float64)
    origin = rot.T @ (np.asarray(ray_origin, dtype=np.float64) - np.asarray(plane.position, dtype=np.float64))
    direction = rot.T @ np.asarray(ray_direction, dtype=np.float64)
    if abs(direction[2]) < 1e-12:
        return None
    t = (plane.plane_depth - origin[2]) / direction[2]
    if t <= 0:
        return None
    hit = origin + t * direction
    height, width = plane.size
    half_h = math.tan(plane.fov / 2.0) * plane.plane_depth
    half_w = plane.aspect * half_h
    u = (hit[0] / half_w + 1.0) * 0.5 * width - 0.5
    v = (hit[1] / half_h + 1.0) * 0.5 * height - 0.5
    if not (-0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
        return None
    return float(u), float(v)
