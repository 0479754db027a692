"""Point-cloud metrics: the DTU protocol (accuracy, completeness, overall) and Tanks and Temples (P, R, F).

DTU (scene units = mm): both clouds voxel-downsampled to ``downsample`` (0.2 mm); predicted points outside the
observability mask are dropped before accuracy; GT points below the ground plane are dropped before
completeness; accuracy = mean prediction→GT nearest distance and completeness = mean GT→prediction distance, each
over distances ≤ ``max_dist`` (20 mm); overall = their mean. The shares of the predicted and GT points that the cut
leaves out are reported beside them (``accuracy_dropped``, ``completeness_dropped``): the protocol never counts a
prediction far from any GT (background kept by the fusion, floaters), so accuracy alone cannot show it.

Tanks and Temples, with the calls of the official toolbox (``EvaluateHisto`` of tanksandtemples.org's
``python_toolbox/evaluation``), through open3d: the prediction is transformed by the alignment (4×4,
``PointCloud.transform``); both clouds are cropped to the crop volume (``SelectionPolygonVolume.crop_point_cloud``,
the volume of the scene's ``*.json`` crop file) and downsampled with ``voxel_down_sample`` (each voxel of edge
τ / 2 by default becomes the mean of its points); ``compute_point_cloud_distance`` gives each point's distance to
the other cloud; precision = fraction of predicted points closer than τ to GT, recall = fraction of GT points closer
than τ to the prediction, F = 2PR / (P + R). The toolbox's refinement of the alignment (ICP on the GT trajectory)
is not part of this: the alignment is used as given.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ramvsnet.errors import InputError

__all__ = ["CropVolume", "DtuMetrics", "ObservabilityMask", "TanksMetrics", "dtu_metrics", "nearest_distances",
           "read_crop_volume", "share_beyond", "tanks_metrics", "voxel_downsample"]


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """(N, 3) → (M, 3): the first point of each occupied voxel of edge ``voxel`` (order of first occurrence).

    The DTU metrics' thinning; Tanks and Temples averages per voxel instead, as its toolbox does (open3d's
    ``voxel_down_sample``, :func:`tanks_metrics`)."""
    if len(points) == 0 or voxel <= 0:
        return points
    keys = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


def nearest_distances(query: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(N,) Euclidean distance of each query point to its nearest reference point (inf if none)."""
    if len(reference) == 0:
        return np.full(len(query), np.inf)
    return cKDTree(reference).query(query, k=1)[0]


@dataclass(frozen=True)
class ObservabilityMask:
    """DTU's ObsMask: mask (X, Y, Z) bool; voxel (i, j, k) spans [origin + res·(i, j, k), … + res)."""

    mask: np.ndarray
    origin: np.ndarray
    resolution: float

    def contains(self, points: np.ndarray) -> np.ndarray:
        index = np.floor((points - self.origin) / self.resolution).astype(np.int64)
        inside = np.all((index >= 0) & (index < np.array(self.mask.shape)), axis=1)
        out = np.zeros(len(points), dtype=bool)
        i = index[inside]
        out[inside] = self.mask[i[:, 0], i[:, 1], i[:, 2]]
        return out


def _require_fields(path: Path, names: tuple[str, ...], present: list[str]) -> None:
    for name in names:
        if name not in present:
            raise InputError(path, name, f"missing field (the file has {', '.join(sorted(present)) or 'none'})")


def read_observability_mask(path: Path) -> ObservabilityMask:
    """An observability mask from DTU's ``ObsMask/ObsMask{scan}_10.mat`` (``ObsMask``, ``BB``, ``Res``: voxel
    (i, j, k) starts at ``BB[0] + Res·(i, j, k)``, as the official MATLAB evaluation indexes it) or from an
    ``.npz`` with ``mask`` (X, Y, Z), ``origin`` (3,) and ``resolution``.

    Raises:
        InputError: unreadable file, missing fields, or fields of the wrong shape (naming the field): the mask must
            be 3-D, the origin 3 finite numbers, the resolution one finite number > 0.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "no such file" if not path.exists() else "is not a file")
    mat = path.suffix.lower() == ".mat"
    names = ("ObsMask", "BB", "Res") if mat else ("mask", "origin", "resolution")
    try:
        if mat:
            from scipy.io import loadmat

            data = loadmat(path)
            _require_fields(path, names, list(data))
            mask, corners, res = (np.asarray(data[name]) for name in names)
            if corners.size != 6:
                raise InputError(path, names[1], f"expected 2×3 bounding-box corners, got shape {corners.shape}")
            origin = corners.reshape(2, 3)[0]
        else:
            with np.load(path) as data:
                _require_fields(path, names, data.files)
                mask, origin, res = (np.asarray(data[name]) for name in names)
    except (OSError, ValueError, TypeError, NotImplementedError, EOFError, zipfile.BadZipFile) as error:
        raise InputError(path, "", f"not an observability mask ({error})") from None
    if mask.ndim != 3 or mask.dtype.kind not in "biuf" or 0 in mask.shape:
        raise InputError(path, names[0], f"expected a non-empty (X, Y, Z) boolean grid, got {mask.dtype} "
                                         f"{mask.shape}")
    if origin.dtype.kind not in "biuf" or origin.size != 3 or not np.all(np.isfinite(origin)):
        raise InputError(path, names[1], f"expected 3 finite numbers, got {origin.dtype} {origin.shape}")
    if res.dtype.kind not in "biuf" or res.size != 1 or not (np.isfinite(res).all() and float(res.ravel()[0]) > 0):
        raise InputError(path, names[2], f"expected one finite number > 0, got {res.dtype} {res.shape}")
    return ObservabilityMask(mask.astype(bool), origin.astype(np.float64).reshape(3), float(res.ravel()[0]))


@dataclass(frozen=True)
class DtuMetrics:
    """accuracy, completeness, overall in scene units; points counted on each side after filtering;
    accuracy_dropped / completeness_dropped: the share of those predicted / GT points farther than ``max_dist`` from
    the other cloud, which accuracy / completeness leave out (nan for an empty side)."""

    accuracy: float
    completeness: float
    overall: float
    pred_points: int
    gt_points: int
    accuracy_dropped: float = float("nan")
    completeness_dropped: float = float("nan")


def dtu_metrics(pred: np.ndarray, gt: np.ndarray, obs_mask: ObservabilityMask | None = None,
                ground_plane: np.ndarray | None = None, downsample: float = 0.2, max_dist: float = 20.0
                ) -> DtuMetrics:
    """The DTU protocol (module docstring). ground_plane: (4,) (a, b, c, d), GT kept where a·x + b·y + c·z + d > 0."""
    pred = voxel_downsample(pred, downsample)
    gt = voxel_downsample(gt, downsample)
    if obs_mask is not None:
        pred = pred[obs_mask.contains(pred)]
    if ground_plane is not None:
        gt = gt[gt @ ground_plane[:3] + ground_plane[3] > 0]
    acc_d = nearest_distances(pred, gt)
    comp_d = nearest_distances(gt, pred)
    dropped = (share_beyond(acc_d, max_dist), share_beyond(comp_d, max_dist))
    acc_d, comp_d = acc_d[acc_d <= max_dist], comp_d[comp_d <= max_dist]
    acc = float(acc_d.mean()) if len(acc_d) else float("nan")
    comp = float(comp_d.mean()) if len(comp_d) else float("nan")
    return DtuMetrics(accuracy=acc, completeness=comp, overall=(acc + comp) / 2, pred_points=len(pred),
                      gt_points=len(gt), accuracy_dropped=dropped[0], completeness_dropped=dropped[1])


def share_beyond(distances: np.ndarray, max_dist: float) -> float:
    """The share of ``distances`` (N,) greater than ``max_dist`` (nan for N = 0)."""
    return float((distances > max_dist).mean()) if len(distances) else float("nan")


@dataclass(frozen=True)
class CropVolume:
    """Tanks and Temples crop: a polygon in the plane of two axes, extruded along ``axis`` over [low, high] (open3d's
    ``SelectionPolygonVolume``, which does the cropping).

    Attributes:
        polygon: (P, 3) vertices, scene units; the coordinates other than ``axis`` are used.
        axis: 0, 1 or 2 (x, y, z): the extrusion axis (the crop file's ``orthogonal_axis``).
        low, high: the extent along ``axis`` (``axis_min``, ``axis_max``).
    """

    polygon: np.ndarray
    axis: int
    low: float
    high: float

    def selection_volume(self) -> Any:
        """This crop as an ``open3d.visualization.SelectionPolygonVolume`` (what the toolbox reads from the json)."""
        import open3d as o3d

        volume = o3d.visualization.SelectionPolygonVolume()
        volume.orthogonal_axis = "XYZ"[self.axis]
        volume.axis_min, volume.axis_max = float(self.low), float(self.high)
        volume.bounding_polygon = o3d.utility.Vector3dVector(np.asarray(self.polygon, dtype=np.float64))
        return volume

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: the points (N, 3) that ``SelectionPolygonVolume.crop_point_cloud`` keeps."""
        inside = np.zeros(len(points), dtype=bool)
        if len(points):
            inside[np.asarray(self.selection_volume().crop_in_polygon(_cloud(points)), dtype=np.int64)] = True
        return inside


def read_crop_volume(path: Path) -> CropVolume:
    """Read a Tanks and Temples ``*.json`` crop file (open3d SelectionPolygonVolume layout).

    Raises:
        InputError: naming ``path``: not a JSON object with ``orthogonal_axis``, ``bounding_polygon``, ``axis_min``
            and ``axis_max``; or, naming the field, a crop that keeps nothing: a polygon of fewer than 3 (x, y, z)
            points or of no area across ``orthogonal_axis``, non-finite numbers, or ``axis_min`` ≥ ``axis_max``.
    """
    try:
        data = json.loads(Path(path).read_text())
        axis = {"x": 0, "y": 1, "z": 2}[str(data["orthogonal_axis"]).lower()]
        polygon = np.asarray(data["bounding_polygon"], dtype=np.float64)
        low, high = float(data["axis_min"]), float(data["axis_max"])
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise InputError(path, "", f"not a crop volume file ({error})") from None
    _check_crop_polygon(path, polygon, axis)
    _check_crop_extent(path, low, high)
    return CropVolume(polygon, axis, low, high)


def _check_crop_polygon(path: Path, polygon: np.ndarray, axis: int) -> None:
    """InputError naming ``bounding_polygon`` unless it is (P ≥ 3, 3) finite points that do not all lie on one line
    across ``axis`` (such a polygon encloses nothing and crops every point away)."""
    if polygon.ndim != 2 or polygon.shape[1] != 3 or len(polygon) < 3:
        raise InputError(path, "bounding_polygon", f"needs at least 3 points of 3 coordinates (x, y, z), got shape "
                                                   f"{polygon.shape}")
    if not np.isfinite(polygon).all():
        raise InputError(path, "bounding_polygon", "holds a non-finite coordinate")
    across = np.delete(polygon, axis, axis=1)  # (P, 2): the coordinates the polygon test uses
    spread = np.linalg.svd(across - across.mean(axis=0), compute_uv=False)
    if not spread[1] > 1e-12 * max(float(spread[0]), 1e-300):
        raise InputError(path, "bounding_polygon", "encloses no area across orthogonal_axis (its points are on one "
                                                   "line): it would crop every point away")


def _check_crop_extent(path: Path, low: float, high: float) -> None:
    """InputError naming ``axis_min``/``axis_max`` unless both are finite and ``low`` < ``high``."""
    for field, value in (("axis_min", low), ("axis_max", high)):
        if not math.isfinite(value):
            raise InputError(path, field, f"must be a finite number, got {value}")
    if not low < high:
        raise InputError(path, "axis_min", f"{low:g} is not below axis_max {high:g}: the crop would keep no point")


@dataclass(frozen=True)
class TanksMetrics:
    """precision, recall, fscore in [0, 1] at threshold tau (scene units)."""

    tau: float
    precision: float
    recall: float
    fscore: float


def _cloud(points: np.ndarray) -> Any:
    """(N, 3) points as an ``open3d.geometry.PointCloud`` (float64)."""
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64).reshape(-1, 3)))


def _distances(source: Any, target: Any) -> np.ndarray:
    """(N,) ``source.compute_point_cloud_distance(target)``; inf for every point when ``target`` is empty."""
    if not target.has_points():
        return np.full(len(source.points), np.inf)
    return np.asarray(source.compute_point_cloud_distance(target), dtype=np.float64)


def tanks_metrics(pred: np.ndarray, gt: np.ndarray, tau: float, voxel: float | None = None,
                  alignment: np.ndarray | None = None, crop: CropVolume | None = None) -> TanksMetrics:
    """The Tanks and Temples protocol with the official toolbox's open3d calls (module docstring).

    Args:
        pred: (N, 3) predicted points, scene units.
        gt: (M, 3) GT points, scene units.
        tau: the distance threshold τ, scene units.
        voxel: the voxel edge of ``voxel_down_sample``; None = τ / 2 (the toolbox's), ≤ 0 = no downsampling.
        alignment: (4, 4) transform applied to the prediction, or None.
        crop: the crop volume applied to both clouds, or None.

    Returns:
        :class:`TanksMetrics`; precision (recall) is 0 when no predicted (GT) point is left.
    """
    source, target = _cloud(pred), _cloud(gt)
    if alignment is not None:
        source.transform(np.asarray(alignment, dtype=np.float64))
    if crop is not None:
        volume = crop.selection_volume()
        source, target = volume.crop_point_cloud(source), volume.crop_point_cloud(target)
    voxel = tau / 2 if voxel is None else voxel
    if voxel > 0:
        source = source.voxel_down_sample(voxel) if source.has_points() else source
        target = target.voxel_down_sample(voxel) if target.has_points() else target
    to_gt, to_pred = _distances(source, target), _distances(target, source)
    precision = float((to_gt < tau).mean()) if len(to_gt) else 0.0
    recall = float((to_pred < tau).mean()) if len(to_pred) else 0.0
    f = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return TanksMetrics(tau=tau, precision=precision, recall=recall, fscore=f)
