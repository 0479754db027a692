"""A DTU-like camera rig: V cameras on a spherical cap around the scene, all looking at its centre.

DTU's 49 positions cover a cap in front of the object at 0.5–0.8 m. Here the V camera centres are spread
evenly over a cap (a Fibonacci spiral: any V, no clustering) of half-angle :data:`CAP_HALF_ANGLE_DEG` around the
direction at elevation :data:`CAP_ELEVATION_DEG` on the camera side (azimuth 0, see
:mod:`ramvsnet.synth.layout`), at :data:`CAMERA_DISTANCE_MM` ± 25 mm from a target point near the object centre
(jittered by ±12 mm per view so that principal axes do not all meet). Cameras are upright (no roll):
OpenCV axes, x right, y down, z forward. With these numbers the visible depths fall in about 425–950 mm.

Intrinsics: square pixels, f = :data:`FOCAL_PER_WIDTH` · W (a 49° horizontal field of view), principal point at
the image centre ((W − 1)/2, (H − 1)/2) — the same for every view.

Other rigs (``ramvsnet synth --rig``, :func:`build_rig`):

- ``dtu-varied`` (:func:`dtu_varied_rig`): the same cap, but the camera distance drawn per scene in
  :data:`DTU_VARIED_DISTANCE_MM` (± 25 mm per view) and the cap sized so that neighbouring cameras are
  :data:`DTU_VARIED_SPACING_MM` apart (drawn per scene) whatever the number of views.
- ``stereo`` (:func:`stereo_rig`): Middlebury-like (the bundled motorcycle pair, f = 1.343 W): a horizontal line of
  cameras with parallel axes (rectified up to ±0.1° of rotation jitter), view 0 in the middle and the others
  alternately right and left of it; the baseline between neighbours gives view 0 a disparity range
  f · b · (1/z_min − 1/z_max) drawn in :data:`STEREO_DISPARITY_RANGE_AT_512` · W / 512 px.
- ``orbit`` (:func:`orbit_rig`): a hand-held COLMAP-style capture: cameras once around the scene on a ring of
  varying height and distance, with roll, pitch and yaw jitter, looking roughly at the centre; one focal length
  per scene.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "CAMERA_DISTANCE_MM",
    "CAP_ELEVATION_DEG",
    "CAP_HALF_ANGLE_DEG",
    "FOCAL_PER_WIDTH",
    "DTU_VARIED_DISTANCE_MM",
    "DTU_VARIED_SPACING_MM",
    "STEREO_DISPARITY_RANGE_AT_512",
    "STEREO_FOCAL_PER_WIDTH",
    "CameraRig",
    "DepthProbe",
    "build_rig",
    "dtu_like_rig",
    "dtu_varied_rig",
    "look_at",
    "orbit_rig",
    "stereo_rig",
]

CAP_ELEVATION_DEG = 45.0
CAP_HALF_ANGLE_DEG = 28.0
CAMERA_DISTANCE_MM = 650.0
FOCAL_PER_WIDTH = 1.1
TARGET_HEIGHT_MM = 40.0
#: ``dtu-varied``: range of the per-scene camera distance (mm) and of the spacing of neighbouring cameras (mm).
DTU_VARIED_DISTANCE_MM = (550.0, 750.0)
DTU_VARIED_SPACING_MM = (50.0, 100.0)
#: ``stereo``: focal length per image width (Middlebury motorcycle: 994.978 px at 741 px) and the disparity range
#: (px at 512 px width) between neighbours in view 0.
STEREO_FOCAL_PER_WIDTH = 994.978 / 741.0
STEREO_DISPARITY_RANGE_AT_512 = (50.0, 60.0)
#: ``stereo``: distance of view 0 from the scene centre (mm) and elevation of its axis (degrees).
STEREO_DISTANCE_MM = (700.0, 900.0)
STEREO_ELEVATION_DEG = (20.0, 35.0)
#: ``orbit``: mean distance (mm), mean elevation (degrees), focal length per width, per scene.
ORBIT_DISTANCE_MM = (550.0, 750.0)
ORBIT_ELEVATION_DEG = (25.0, 45.0)
ORBIT_FOCAL_PER_WIDTH = (0.9, 1.2)

#: Casts one view: (extrinsic (4, 4), intrinsic (3, 3), height, width) → (H, W) GT depth (0 = nothing).
DepthProbe = Callable[[np.ndarray, np.ndarray, int, int], np.ndarray]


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


def _intrinsics(focal: float, height: int, width: int, views: int) -> np.ndarray:
    k = np.array([[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
    return np.repeat(k[None], views, axis=0)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: rotation by ``angle`` (radians) about the unit ``axis``."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _jitter(extrinsic: np.ndarray, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotate a camera about its own axes (z: roll, x: pitch, y: yaw; radians), keeping its centre."""
    rot, trans = extrinsic[:3, :3], extrinsic[:3, 3]
    centre = -rot.T @ trans
    delta = _rotation(np.array([0.0, 0.0, 1.0]), roll) @ _rotation(np.array([1.0, 0.0, 0.0]), pitch) \
        @ _rotation(np.array([0.0, 1.0, 0.0]), yaw)
    new = delta @ rot
    out = np.eye(4)
    out[:3, :3] = new
    out[:3, 3] = -new @ centre
    return out


def dtu_varied_rig(views: int, height: int, width: int, rng: np.random.Generator) -> CameraRig:
    """The DTU-like cap with the distance drawn per scene and the cap sized for a drawn neighbour spacing.

    The cap's area is V · s² · √3/2 (hexagonal packing of the Fibonacci spiral with spacing s), its half-angle
    at most 60°.
    """
    distance = rng.uniform(*DTU_VARIED_DISTANCE_MM)
    spacing = rng.uniform(*DTU_VARIED_SPACING_MM)
    area = views * spacing**2 * np.sqrt(3.0) / 2.0
    cos_cap = max(1.0 - area / (2.0 * np.pi * distance**2), np.cos(np.deg2rad(60.0)))
    i = np.arange(views) + 0.5
    cos_t = 1.0 - (1.0 - cos_cap) * i / views
    sin_t = np.sqrt(1.0 - cos_t**2)
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
    el = np.deg2rad(CAP_ELEVATION_DEG + rng.uniform(-10.0, 10.0))
    axis = np.array([np.cos(el), 0.0, np.sin(el)])
    e1 = np.array([-np.sin(el), 0.0, np.cos(el)])
    e2 = np.cross(axis, e1)
    dirs = local[:, :1] * e2 + local[:, 1:2] * e1 + local[:, 2:3] * axis
    dist = distance + rng.uniform(-25.0, 25.0, size=views)
    targets = np.array([0.0, 0.0, TARGET_HEIGHT_MM]) + rng.uniform(-12.0, 12.0, size=(views, 3))
    centres = targets + dirs * dist[:, None]
    extrinsics = np.stack([look_at(c, t) for c, t in zip(centres, targets)])  # V small: a loop over views
    return CameraRig(extrinsics, _intrinsics(FOCAL_PER_WIDTH * width, height, width, views), height, width)


def stereo_rig(views: int, height: int, width: int, rng: np.random.Generator, probe: DepthProbe) -> CameraRig:
    """A rectified-ish horizontal line of parallel cameras (Middlebury-like), baseline from view 0's depths.

    Args:
        views, height, width, rng: as :func:`dtu_like_rig`.
        probe: casts view 0 to measure its depth range (z_min, z_max of the pixels that see a surface).

    Returns:
        The :class:`CameraRig`; view 0 in the middle of the line, view k at offset
        (+1, −1, +2, −2, ...)[k − 1] · b along view 0's x axis.
    """
    distance = rng.uniform(*STEREO_DISTANCE_MM)
    az = np.deg2rad(rng.uniform(-15.0, 15.0))
    el = np.deg2rad(rng.uniform(*STEREO_ELEVATION_DEG))
    target = np.array([0.0, 0.0, TARGET_HEIGHT_MM]) + rng.uniform(-15.0, 15.0, size=3)
    centre0 = target + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    reference = look_at(centre0, target)
    focal = STEREO_FOCAL_PER_WIDTH * width
    k = _intrinsics(focal, height, width, views)
    disparity = rng.uniform(*STEREO_DISPARITY_RANGE_AT_512) * width / 512.0
    depth = probe(reference, k[0], height, width)
    valid = depth[depth > 0]
    if valid.size >= 2 and valid.max() > valid.min():
        baseline = disparity / (focal * (1.0 / valid.min() - 1.0 / valid.max()))
    else:
        baseline = 60.0
    steps = np.array([0] + [(j + 2) // 2 * (1 if j % 2 == 0 else -1) for j in range(views - 1)], dtype=np.float64)
    rot = reference[:3, :3]
    right, down, forward = rot
    extrinsics = [reference]
    for step in steps[1:]:  # V small: a loop over views
        centre = centre0 + step * baseline * right + rng.uniform(-0.2, 0.2) * down + rng.uniform(-0.2, 0.2) * forward
        cam = np.eye(4)
        cam[:3, :3] = rot
        cam[:3, 3] = -rot @ centre
        angles = np.deg2rad(rng.uniform(-0.1, 0.1, size=3))
        extrinsics.append(_jitter(cam, *angles))
    return CameraRig(np.stack(extrinsics), k, height, width)


def orbit_rig(views: int, height: int, width: int, rng: np.random.Generator) -> CameraRig:
    """A hand-held orbit: once around the scene, height and distance varying along the ring, jittered pose.

    Per scene: mean distance in :data:`ORBIT_DISTANCE_MM`, mean elevation in :data:`ORBIT_ELEVATION_DEG`, focal
    length f = :data:`ORBIT_FOCAL_PER_WIDTH` · W. Per view: azimuth 360° · k / V plus jitter of 15 % of the step;
    distance ± 12 % (a slow wave) ± 15 mm; elevation ± 10° (a wave) ± 2°; target ± 15 mm around the centre; roll
    N(0, 1.5°), pitch and yaw N(0, 1°), each clipped at 3σ.
    """
    distance = rng.uniform(*ORBIT_DISTANCE_MM)
    elevation = rng.uniform(*ORBIT_ELEVATION_DEG)
    focal = rng.uniform(*ORBIT_FOCAL_PER_WIDTH) * width
    start = rng.uniform(0.0, 2 * np.pi)
    phase = rng.uniform(0.0, 2 * np.pi, size=2)
    step = 2 * np.pi / views
    az = start + step * np.arange(views) + rng.uniform(-0.15, 0.15, size=views) * step
    rel = az - start
    dist = distance * (1.0 + 0.12 * np.sin(rel + phase[0])) + rng.normal(0.0, 15.0, size=views)
    el = np.deg2rad(elevation + 10.0 * np.sin(2 * rel + phase[1]) + np.clip(rng.normal(0.0, 2.0, size=views), -6, 6))
    targets = np.array([0.0, 0.0, TARGET_HEIGHT_MM]) + np.clip(rng.normal(0.0, 15.0, size=(views, 3)), -45, 45)
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    centres = targets + dirs * dist[:, None]
    roll = np.deg2rad(np.clip(rng.normal(0.0, 1.5, size=views), -4.5, 4.5))
    tilt = np.deg2rad(np.clip(rng.normal(0.0, 1.0, size=(views, 2)), -3.0, 3.0))
    extrinsics = np.stack([_jitter(look_at(c, t), r, p, y)
                           for c, t, r, (p, y) in zip(centres, targets, roll, tilt)])  # V small: a loop over views
    return CameraRig(extrinsics, _intrinsics(focal, height, width, views), height, width)


def build_rig(kind: str, views: int, height: int, width: int, rng: np.random.Generator,
              probe: DepthProbe | None = None) -> CameraRig:
    """The rig named ``kind`` (``dtu``, ``dtu-varied``, ``stereo``, ``orbit``); ``probe`` is needed by ``stereo``."""
    if kind == "dtu":
        return dtu_like_rig(views, height, width, rng)
    if kind == "dtu-varied":
        return dtu_varied_rig(views, height, width, rng)
    if kind == "stereo":
        if probe is None:
            raise ValueError("the stereo rig needs a depth probe")
        return stereo_rig(views, height, width, rng, probe)
    if kind == "orbit":
        return orbit_rig(views, height, width, rng)
    raise ValueError(f"unknown rig {kind!r}")
