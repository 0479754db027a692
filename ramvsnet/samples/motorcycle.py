"""Middlebury 2014 "Motorcycle" as a two-view scene folder with dense GT depth.

Source: ``skimage.data.stereo_motorcycle()`` (bundled with scikit-image) returns the rectified left and right
images, (500, 741, 3) uint8, and the left view's GT disparity (500, 741) float32, non-finite where unknown. They
are the benchmark's images downsampled 4× by scikit-image, with its calibration (scikit-image's docstring):
f = 994.978 px, cx = 311.193, cy = 254.877, doffs = 31.086 px, baseline = 193.001 mm.

Geometry (Middlebury's convention): both cameras share f and cy; the right camera's principal point is
``cx + doffs`` and its centre is the left one moved by the baseline along +x. A left pixel at column u with
disparity d is seen in the right image at column ``u − d``, at depth ``Z = baseline · f / (d + doffs)`` (mm).
So view 0 (left) has the identity extrinsic and view 1 (right) the extrinsic ``[I | (−baseline, 0, 0)]``.

GT depth: view 0 straight from the disparity (0 where it is non-finite). View 1 by forward-warping view 0: along
each row, neighbouring left pixels whose depths differ by < 2 % span a segment of the right row; the right pixel
centres inside it get the linearly interpolated disparity, and a z-buffer keeps the nearest surface. Right
pixels that the left camera does not see (occlusions, image border) have no GT (0).

Regions: boundary masks from the GT depth as for synthetic scenes (:mod:`ramvsnet.synth.regions`); as no
material is known, "textureless" is measured: pixels with GT whose mean gradient magnitude (Sobel, gray, over a
7×7 window) is below 3 gray levels per pixel, away from depth boundaries.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ramvsnet import __version__
from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.images import write_image, write_mask
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import write_pfm
from ramvsnet.synth.destination import build_scene_folder
from ramvsnet.synth.regions import boundary_mask
from ramvsnet.synth.view_selection import point_visibility, select_sources, view_selection_scores

__all__ = ["MOTORCYCLE", "StereoCalibration", "StereoScene", "load_motorcycle", "write_motorcycle_scene"]


@dataclass(frozen=True)
class StereoCalibration:
    """A rectified Middlebury pair's calibration (pixels of the images as stored; baseline in mm)."""

    focal: float
    cx: float
    cy: float
    doffs: float
    baseline_mm: float

    def depth_from_disparity(self, disparity: np.ndarray) -> np.ndarray:
        """Depth (mm) ``baseline · f / (d + doffs)``; 0 where d is not finite."""
        ok = np.isfinite(disparity)
        out = np.zeros(disparity.shape, dtype=np.float64)
        out[ok] = self.baseline_mm * self.focal / (disparity[ok] + self.doffs)
        return out.astype(np.float32)


#: The calibration of ``skimage.data.stereo_motorcycle`` (Middlebury 2014, 4× downsampled).
MOTORCYCLE = StereoCalibration(focal=994.978, cx=311.193, cy=254.877, doffs=31.086, baseline_mm=193.001)


@dataclass(frozen=True, eq=False)
class StereoScene:
    """Two views (0 = left, 1 = right).

    Attributes:
        images: (2, H, W, 3) uint8 RGB.
        depths: (2, H, W) float32 GT depth, mm; 0 = unknown.
        intrinsics: (2, 3, 3) float64.
        extrinsics: (2, 4, 4) float64 world (= left camera) → camera.
    """

    images: np.ndarray
    depths: np.ndarray
    intrinsics: np.ndarray
    extrinsics: np.ndarray


def _right_depth(disparity: np.ndarray, calib: StereoCalibration, rel_jump: float = 0.02) -> np.ndarray:
    """Forward-warp the left disparity into the right view (see the module docstring) → right depth (mm)."""
    h, w = disparity.shape
    ok = np.isfinite(disparity)
    d = np.where(ok, disparity, 0.0).astype(np.float64)
    u = np.arange(w, dtype=np.float64)
    xa, xb = u[:-1] - d[:, :-1], u[1:] - d[:, 1:]  # right columns of neighbouring left pixels, (H, W−1)
    da, db = d[:, :-1], d[:, 1:]
    za, zb = calib.depth_from_disparity(np.where(ok[:, :-1], da, np.nan)), \
        calib.depth_from_disparity(np.where(ok[:, 1:], db, np.nan))
    seg = ok[:, :-1] & ok[:, 1:] & (np.abs(za - zb) <= rel_jump * np.minimum(za, zb))
    lo, hi = np.minimum(xa, xb), np.maximum(xa, xb)
    best = np.full(h * w, -np.inf)
    rows = np.broadcast_to(np.arange(h)[:, None], xa.shape)
    for k in range(4):  # a segment spans at most a few right pixels (longer ones are not continuous)
        col = np.ceil(lo - 1e-9) + k
        inside = seg & (col <= hi + 1e-9) & (col >= 0) & (col <= w - 1)
        span = np.where(hi - lo > 1e-9, hi - lo, 1.0)
        s = np.clip((col - xa) / np.where(xb >= xa, span, -span), 0.0, 1.0)
        disp = da + s * (db - da)
        flat = (rows * w + col.astype(np.int64))[inside]
        np.maximum.at(best, flat, disp[inside])
    best = best.reshape(h, w)
    return calib.depth_from_disparity(np.where(np.isfinite(best), best, np.nan))


def load_motorcycle() -> StereoScene:
    """The Motorcycle pair with calibration and GT depth of both views."""
    import skimage.data

    left, right, disparity = skimage.data.stereo_motorcycle()
    calib = MOTORCYCLE
    k_left = np.array([[calib.focal, 0.0, calib.cx], [0.0, calib.focal, calib.cy], [0.0, 0.0, 1.0]])
    k_right = k_left.copy()
    k_right[0, 2] += calib.doffs
    e_right = np.eye(4)
    e_right[0, 3] = -calib.baseline_mm
    depths = np.stack([calib.depth_from_disparity(disparity), _right_depth(disparity, calib)])
    return StereoScene(np.stack([left, right]), depths, np.stack([k_left, k_right]), np.stack([np.eye(4), e_right]))


def _textureless(image: np.ndarray, depth: np.ndarray, boundary: np.ndarray, threshold: float = 3.0) -> np.ndarray:
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    energy = cv2.blur(np.sqrt(gx * gx + gy * gy), (7, 7))
    return (energy < threshold) & (depth > 0) & ~boundary


def _render_into(folder: Path) -> None:
    scene = load_motorcycle()
    for sub in ("images", "cams", "depths", "regions", "gt"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    depth_num = 192
    for view in range(2):
        vid = f"{view:08d}"
        depth = scene.depths[view]
        valid = depth[depth > 0]
        d_min, d_max = float(np.floor(valid.min() * 0.98)), float(np.ceil(valid.max() * 1.02))
        write_image(folder / "images" / f"{vid}.png", scene.images[view])
        write_pfm(folder / "depths" / f"{vid}.pfm", depth)
        write_cam_file(folder / "cams" / f"{vid}_cam.txt",
                       CamFile(scene.extrinsics[view], scene.intrinsics[view], d_min,
                               (d_max - d_min) / (depth_num - 1), depth_num, d_max))
        boundary = boundary_mask(depth)
        write_mask(folder / "regions" / f"{vid}_boundary.png", boundary)
        write_mask(folder / "regions" / f"{vid}_textureless.png", _textureless(scene.images[view], depth, boundary))
    # GT points: the left view's depth back-projected (world = left camera), coloured by the left image.
    depth = scene.depths[0]
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols].astype(np.float64)
    k = scene.intrinsics[0]
    points = np.stack([(cols - k[0, 2]) / k[0, 0] * z, (rows - k[1, 2]) / k[1, 1] * z, z], axis=1)
    colors = scene.images[0][rows, cols]
    _write_points(folder / "gt" / "points.ply", points, colors)
    pick = points[:: max(1, len(points) // 4096)]
    seen = point_visibility(pick, scene.depths, scene.extrinsics, scene.intrinsics)
    centres = np.stack([-e[:3, :3].T @ e[:3, 3] for e in scene.extrinsics])
    write_pair_file(folder / "pair.txt", select_sources(view_selection_scores(pick, seen, centres), 1))
    info = {
        "generator": "ramvsnet.samples.motorcycle",
        "version": __version__,
        "units": "mm",
        "source": "Middlebury 2014 stereo, Motorcycle (perfect calibration), default exposure, downsampled 4x, "
                  "as shipped by scikit-image (skimage.data.stereo_motorcycle)",
        "citation": "D. Scharstein et al., High-resolution stereo datasets with subpixel-accurate ground truth, "
                    "GCPR 2014",
        "licence": "the terms of the Middlebury stereo datasets apply (https://vision.middlebury.edu/stereo/data/)",
        "calibration": {"focal": MOTORCYCLE.focal, "cx": MOTORCYCLE.cx, "cy": MOTORCYCLE.cy,
                        "doffs": MOTORCYCLE.doffs, "baseline_mm": MOTORCYCLE.baseline_mm},
        "views": {"0": "left", "1": "right (cx + doffs, centre at +baseline along x)"},
        "gt": {"depths": "view 0 from the disparity; view 1 forward-warped from view 0 (0 = unknown)",
               "points": "gt/points.ply: view 0 back-projected, coloured by its image"},
        "regions": {"boundary": "within 2 px of a > 2 % relative depth jump",
                    "textureless": "measured: 7x7 mean Sobel gradient < 3 gray levels/px, GT known, no boundary"},
    }
    (folder / "scene.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")


def _write_points(path: Path, points: np.ndarray, colors: np.ndarray) -> None:
    import open3d as o3d

    from ramvsnet.io.atomic import atomic_path

    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(points.astype(np.float32)))
    cloud.point.colors = o3d.core.Tensor(np.ascontiguousarray(colors, dtype=np.uint8))
    with atomic_path(path) as tmp:
        if not o3d.t.io.write_point_cloud(str(tmp), cloud, write_ascii=False, compressed=False):
            raise OSError(f"open3d could not write {path}")


def write_motorcycle_scene(out: str | Path, *, overwrite: bool = False) -> Path:
    """Write the Motorcycle pair as the scene folder ``out`` (atomically).

    Args:
        out: the scene folder; it must not exist, be empty, or (with ``overwrite``) hold a scene.
        overwrite: replace an existing scene folder.

    Returns:
        ``out`` as a Path.

    Raises:
        InputError: ``out`` unwritable, holding a scene without ``overwrite``, or holding other files.
    """
    return build_scene_folder(out, _render_into, overwrite=overwrite)
