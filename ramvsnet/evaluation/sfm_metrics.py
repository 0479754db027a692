"""Depth of a run scored against a scene's sparse SfM points (``SCENE/sfm/<id>.npy``, written by ``import colmap``).

Each ``sfm/<id>.npy`` holds float32 (M, 3) rows (u, v, depth): an SfM point the view observes, in the scene image's
pixels (centres at integer coordinates) and camera z (scene units). A run may hold depth maps of another size than
the scene's images (``infer --max-size``); its ``cams/`` give the intrinsics of its grid, so each point is carried
over exactly: back-projected with the scene's K at its depth, projected with the run's K (the extrinsic is the
same). The predicted depth is read at the nearest pixel (no blending across depth edges); points outside the run's
image, or where the prediction is not a finite positive depth, count against ``coverage`` and not in the errors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ramvsnet.data.scene_folder import SceneFolder
from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder

__all__ = ["SFM_DIR", "SfmDepthMetrics", "has_sfm_points", "read_sfm_points", "sample_nearest",
           "scene_to_run_pixels", "sfm_depth_metrics", "sfm_points_path"]

#: The scene subfolder holding each view's SfM points.
SFM_DIR = "sfm"


@dataclass(frozen=True)
class SfmDepthMetrics:
    """Depth errors at SfM points, pooled over views.

    Attributes:
        views: views with SfM points.
        points: SfM points scored (a valid prediction at their pixel).
        coverage: points scored / SfM points of those views.
        abs_rel: mean |p − g| / g.
        median_rel: median |p − g| / g.
        within_1pct, within_2pct: fraction with |p − g| / g < 1 %, 2 %.
    """

    views: int
    points: int
    coverage: float
    abs_rel: float
    median_rel: float
    within_1pct: float
    within_2pct: float


def sfm_points_path(scene_root: str | Path, view_id: int) -> Path:
    """``SCENE/sfm/<id>.npy``."""
    return Path(scene_root) / SFM_DIR / f"{view_id:08d}.npy"


def has_sfm_points(scene_root: str | Path) -> bool:
    """True when the scene has an ``sfm/`` folder."""
    return (Path(scene_root) / SFM_DIR).is_dir()


def read_sfm_points(path: str | Path) -> np.ndarray:
    """(M, 3) float64 (u, v, depth) of one view.

    Raises:
        InputError: unreadable file, not an (M, 3) numeric array, or non-finite / non-positive depths.
    """
    path = Path(path)
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as error:
        raise InputError(path, "", f"cannot read SfM points ({error})") from None
    if array.ndim != 2 or array.shape[1] != 3 or not np.issubdtype(array.dtype, np.number):
        raise InputError(path, "shape", f"expected a numeric (M, 3) array of u, v, depth, got {array.dtype} "
                                        f"{array.shape}")
    array = array.astype(np.float64)
    if not np.all(np.isfinite(array)) or np.any(array[:, 2] <= 0):
        raise InputError(path, "depth", "holds non-finite values or depths ≤ 0")
    return array


def scene_to_run_pixels(uvd: np.ndarray, scene_intrinsic: np.ndarray, run_intrinsic: np.ndarray) -> np.ndarray:
    """(M, 2) run-grid pixels of scene-grid points (u, v, depth): ``π(K_run · d · K_scene⁻¹ (u, v, 1))``."""
    homog = np.concatenate([uvd[:, :2], np.ones((len(uvd), 1))], axis=1)
    cam = (homog @ np.linalg.inv(scene_intrinsic).T) * uvd[:, 2:3]
    pix = cam @ np.asarray(run_intrinsic, dtype=np.float64).T
    return pix[:, :2] / pix[:, 2:3]


def sample_nearest(depth: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(M,) ``depth`` (H, W) at the nearest pixel of each (u, v) in ``uv`` (M, 2); NaN outside the image."""
    height, width = depth.shape
    col, row = np.rint(uv[:, 0]), np.rint(uv[:, 1])
    inside = np.isfinite(col) & np.isfinite(row) & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    out = np.full(len(uv), np.nan)
    out[inside] = depth[row[inside].astype(np.int64), col[inside].astype(np.int64)]
    return out


def sfm_depth_metrics(pairs: Sequence[tuple[RunFolder, SceneFolder]]) -> SfmDepthMetrics | None:
    """Errors of every run's depth at its scene's SfM points, pooled; None when no view has SfM points.

    Raises:
        InputError: an unreadable SfM file, depth map or run cam file.
    """
    preds, gts = [], []
    views = total = 0
    for run, scene in pairs:
        for view_id in run.info().view_ids:  # a loop over views, each vectorised over its points
            path = sfm_points_path(scene.root, view_id)
            view = scene.views.get(view_id)
            if view is None or not path.is_file():
                continue
            uvd = read_sfm_points(path)
            pred_map = run.read_depth(view_id)
            uv = scene_to_run_pixels(uvd, view.cam.intrinsic, run.read_cam(view_id).intrinsic)
            pred = sample_nearest(pred_map, uv)
            valid = np.isfinite(pred) & (pred > 0)
            views += 1
            total += len(uvd)
            preds.append(pred[valid])
            gts.append(uvd[valid, 2])
    if not views:
        return None
    pred, gt = np.concatenate(preds), np.concatenate(gts)
    if not len(gt):
        nan = float("nan")
        return SfmDepthMetrics(views, 0, 0.0, nan, nan, nan, nan)
    rel = np.abs(pred - gt) / gt
    return SfmDepthMetrics(views=views, points=int(len(gt)), coverage=float(len(gt) / max(total, 1)),
                           abs_rel=float(rel.mean()), median_rel=float(np.median(rel)),
                           within_1pct=float((rel < 0.01).mean()), within_2pct=float((rel < 0.02).mean()))
