"""A DTU-like camera rig: V cameras on a spherical cap around the scene, all looking at its centre.

DTU's 49 positions cover a cap in front of the object at 0.5–0.8 m. Here the V camera centres are spread
evenly over a cap (a Fibonacci spiral: any V, no clustering) of half-angle :data:`CAP_HALF_ANGLE_DEG` around the
direction at elevation :data:`CAP_ELEVATION_DEG` on the camera side (azimuth 0, see
:mod:`ramvsnet.synth.layout`), at :data:`CAMERA_DISTANCE_MM` ± 25 mm from a target point near the object centre
(jittered by ±12 mm per view so that principal axes do not all meet). Cameras are upright (no roll):
OpenCV axes, x right, y down, z forward. With these numbers the visible depths fall in about 425–950 mm.

Intrinsics: square pixels, f = :data:`FOCAL_PER_WIDTH` · W (a 49° horizontal field of view), principal point at
the image centre ((W − 1)/2, (H − 1)/2) — the same for every view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "CAMERA_DISTANCE_MM",
    "CAP_ELEVATION_DEG",
    "CAP_HALF_ANGLE_DEG",
    "FOCAL_PER_WIDTH",
    "CameraRig",
    "dtu_like_rig",
    "look_at",
]

CAP_ELEVATION_DEG = 45.0
CAP_HALF_ANGLE_DEG = 28.0
CAMERA_DISTANCE_MM = 650.0
FOCAL_PER_WIDTH = 1.1
TARGET_HEIGHT_MM = 40.0


@dataclass(frozen=True, eq=False)
class CameraRig:
    """V pinhole cameras.

    Attributes:
        extrinsics: (V, 4, 4) float64 world→camera.
        intrinsics: (V, 3, 3) float64 pixel intrinsics (OpenCV convention).
        height, width: image size, pixels.
    """

    extrinsics: np.ndarray
    intrinsics: np.ndarray
    height: int
    width: int

    @property
    def centres(self) -> np.ndarray:
        """(V, 3) camera centres in world coordinates, mm."""
        rot = self.extrinsics[:, :3, :3]
        return -np.einsum("vji,vj->vi", rot, self.extrinsics[:, :3, 3])

    @property
    def count(self) -> int:
        return int(self.extrinsics.shape[0])


def look_at(centre: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """World→camera 4×4 of an upright OpenCV camera at ``centre`` looking at ``target`` (both (3,), mm).

    ``up`` (default world +z) appears as image up (−y).
    """
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    forward = target - centre
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right = right / np.linalg.norm(right)
    down = np.cross(forward, right)
    rot = np.stack([right, down, forward])  # rows: camera axes in world coordinates
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = -rot @ centre
    return out


def dtu_like_rig(views: int, height: int, width: int, rng: np.random.Generator) -> CameraRig:
    """Cameras on a spherical cap around the scene centre.

    Args:
        views: number of cameras V (≥ 1).
        height, width: image size H, W in pixels.
        rng: draws the distance and target jitter.

    Returns:
        The :class:`CameraRig`, views in spiral order from the cap centre outwards.
    """
    i = np.arange(views) + 0.5
    cos_cap = np.cos(np.deg2rad(CAP_HALF_ANGLE_DEG))
    cos_t = 1.0 - (1.0 - cos_cap) * i / views
    sin_t = np.sqrt(1.0 - cos_t**2)
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)  # cap around +z
    el = np.deg2rad(CAP_ELEVATION_DEG)
    axis = np.array([np.cos(el), 0.0, np.sin(el)])
    e1 = np.array([-np.sin(el), 0.0, np.cos(el)])  # towards the zenith
    e2 = np.cross(axis, e1)
    dirs = local[:, :1] * e2 + local[:, 1:2] * e1 + local[:, 2:3] * axis
    distance = CAMERA_DISTANCE_MM + rng.uniform(-25.0, 25.0, size=views)
    targets = np.array([0.0, 0.0, TARGET_HEIGHT_MM]) + rng.uniform(-12.0, 12.0, size=(views, 3))
    centres = targets + dirs * distance[:, None]
    extrinsics = np.stack([look_at(c, t) for c, t in zip(centres, targets)])  # V small: a loop over views
    f = FOCAL_PER_WIDTH * width
    k = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return CameraRig(extrinsics, np.repeat(k[None], views, axis=0), height, width)
