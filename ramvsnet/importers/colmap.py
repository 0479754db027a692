"""A COLMAP sparse model (binary or text) as a scene folder (``ramvsnet import colmap``; docs/IMPORT.md).

What is read: ``cameras``, ``images`` and ``points3D`` (``.bin`` or ``.txt``; ``rigs``/``frames`` of COLMAP ≥ 3.12
are read when present) through ``pycolmap``, and each registered image from ``IMAGES_DIR/<COLMAP image name>``.
Pinhole cameras (``PINHOLE``, ``SIMPLE_PINHOLE``) are taken as they are. Any other model (lens distortion) is
refused unless ``ColmapImportConfig.undistort`` (``--undistort``): then pycolmap's ``undistort_images`` (COLMAP's
``image_undistorter``, :mod:`ramvsnet.importers.undistort`) first writes a pinhole copy of the model and its
images into the staging folder, and that copy is imported; scene.json's ``undistortion`` block says so.

What is written (a scene folder, docs/FOLDERS.md, plus ``sfm/``)::

    images/00000000.png|jpg   the views in COLMAP image-name order (the mapping is in scene.json); a file that
                              needs no crop or resize is copied byte for byte, any other is written as PNG
    cams/00000000_cam.txt     world→camera extrinsic (COLMAP's cam_from_world), K of the written image,
                              "DEPTH_MIN DEPTH_INTERVAL DEPTH_NUM DEPTH_MAX"
    pair.txt                  MVSNet's view-selection score over shared SfM points, top ``sources`` per view
    sfm/00000000.npy          float32 (M, 3): (u, v, depth) of each SfM point the view observes, in the written
                              image's pixels (centres at integers) and camera z, scene units
    scene.json                provenance: generator "colmap import", source paths, camera models, crop/resize,
                              the original name → view id mapping

Conventions and choices:

* **Pixel centres.** COLMAP puts pixel centres at +0.5, this project at integers (docs/ARCHITECTURE.md), so the
  cam file's principal point is COLMAP's minus 0.5.
* **One image size.** COLMAP's undistorter gives each image its own size (e.g. 658 vs 659 rows). Every image is
  cropped to the smallest height and the smallest width over the views, centred (the top/left offset is
  ``(H − h) // 2``, ``(W − w) // 2``; the principal point shifts by it; no pixel is ever resampled by the crop).
  Then, with ``max_size``, the crop is shrunk (never enlarged) so that its longer side is at most ``max_size``
  (each side ``round(side · max_size / longer side)``, cv2 area interpolation) and K is rescaled with the
  half-pixel convention (:func:`ramvsnet.geometry.projection.scale_intrinsics_for_resize`), as ``infer`` does.
* **Depth range.** Per view, from the depths (camera z) of the SfM points it observes inside the written image:
  the 1st and 99th percentiles ``lo``, ``hi``, widened by a relative margin ``m`` (default 0.1):
  ``DEPTH_MIN = lo·(1 − m)``, ``DEPTH_MAX = hi·(1 + m)``, ``DEPTH_NUM`` planes (default 192),
  ``DEPTH_INTERVAL = (DEPTH_MAX − DEPTH_MIN) / (DEPTH_NUM − 1)``.
* **sfm/ points** are the SfM points projected through the written camera (not the detected keypoints), so that
  (u, v, depth) back-projects exactly onto the 3D point; points that fall outside the crop or behind the camera
  are left out.
* **Pairs.** ``score(i, j) = Σ_p G(θ_ij(p))`` over the points both views observe,
  :func:`pair_scores` (θ0 = 5°, σ1 = 1, σ2 = 10; the score of ``ramvsnet.synth.view_selection``, computed from
  the sparse observations), top ``sources`` per view, best first (ties: lower id).
"""

from __future__ import annotations

import json
import logging
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ramvsnet import __version__
from ramvsnet.errors import InputError
from ramvsnet.geometry.projection import crop_intrinsics, scale_intrinsics_for_resize
from ramvsnet.importers.undistort import undistort_model, undistorter_name
from ramvsnet.io.cam_file import DEFAULT_DEPTH_NUM, MAX_DEPTH_NUM, CamFile, write_cam_file
from ramvsnet.io.images import read_image, read_image_size, write_image
from ramvsnet.io.pair_file import PairFile, write_pair_file

__all__ = [
    "DEPTH_PERCENTILES",
    "PINHOLE_MODELS",
    "ColmapImportConfig",
    "ColmapModel",
    "ColmapView",
    "ImportPlan",
    "check_destination",
    "import_colmap",
    "pair_scores",
    "plan_import",
    "read_colmap_model",
]

#: The COLMAP camera models taken as they are (no distortion parameters).
PINHOLE_MODELS = ("PINHOLE", "SIMPLE_PINHOLE")
#: Percentiles of a view's SfM point depths that bound its depth range before the margin.
DEPTH_PERCENTILES = (1.0, 99.0)
#: The three files a COLMAP model needs.
_MODEL_FILES = ("cameras", "images", "points3D")
#: Image suffixes copied byte for byte when no crop or resize is needed (written suffix in the value).
_COPY_SUFFIXES = {".png": ".png", ".jpg": ".jpg", ".jpeg": ".jpg"}

#: Called as ``progress(1, number of views)`` after each view is written.
Progress = Callable[[int, int], None]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ColmapImportConfig:
    """Settings of one import.

    Attributes:
        max_size: longest image side after resizing, pixels (None: keep the common crop's size).
        sources: source views kept per view in pair.txt.
        depth_num: DEPTH_NUM written in the cam files (2 to the cam reader's MAX_DEPTH_NUM).
        depth_margin: relative widening of the percentile depth range (DEPTH_MIN = lo·(1 − m), DEPTH_MAX =
            hi·(1 + m)).
        undistort: undistort a model with non-pinhole cameras first (pycolmap) instead of refusing it.
    """

    max_size: int | None = None
    sources: int = 10
    depth_num: int = DEFAULT_DEPTH_NUM
    depth_margin: float = 0.1
    undistort: bool = False

    def validate(self) -> None:
        """Raise InputError (naming the option) for an impossible setting."""
        if self.max_size is not None and self.max_size < 8:
            raise InputError("--max-size", "", f"must be at least 8 pixels, got {self.max_size}")
        if self.sources < 1:
            raise InputError("--sources", "", f"must be at least 1, got {self.sources}")
        if not 2 <= self.depth_num <= MAX_DEPTH_NUM:  # the bound the cam file reader enforces
            raise InputError("--depth-num", "", f"must be an integer in 2..{MAX_DEPTH_NUM}, got {self.depth_num}")
        if not (math.isfinite(self.depth_margin) and 0.0 <= self.depth_margin < 1.0):
            raise InputError("--depth-margin", "", f"must lie in [0, 1), got {self.depth_margin}")


@dataclass(frozen=True)
class ColmapView:
    """One registered COLMAP image, before any crop or resize.

    Attributes:
        image_id, camera_id: COLMAP's ids.
        name: COLMAP's image name (a path relative to IMAGES_DIR).
        model: COLMAP camera model name ("PINHOLE" or "SIMPLE_PINHOLE"; any model where distortion is allowed).
        image_path: the image file.
        size: (H, W) of the image, pixels.
        intrinsic: (3, 3) K in this project's convention (pixel centres at integers: COLMAP's principal point
            − 0.5); for a distorted camera, the K of its focal lengths and principal point.
        extrinsic: (4, 4) world→camera.
        points: (M,) int64 indices into :attr:`ColmapModel.points` of the SfM points the image observes.
        unknown_points: how many of the image's observations name a point id that points3D lacks (ignored; a
            points3D with its header only, as in known-pose workflows, leaves all of them unknown).
    """

    image_id: int
    camera_id: int
    name: str
    model: str
    image_path: Path
    size: tuple[int, int]
    intrinsic: np.ndarray
    extrinsic: np.ndarray
    points: np.ndarray
    unknown_points: int = 0


@dataclass(frozen=True)
class ColmapModel:
    """A COLMAP model with its images located.

    Attributes:
        root: the model folder.
        images_dir: the folder the image names are relative to.
        format: "binary" or "text".
        views: the registered images, sorted by COLMAP image name.
        points: (P, 3) float64 SfM points in world coordinates.
    """

    root: Path
    images_dir: Path
    format: str
    views: list[ColmapView]
    points: np.ndarray

    def model_file(self, kind: str) -> Path:
        """The path of ``cameras``, ``images`` or ``points3D`` in this model's format."""
        return self.root / f"{kind}.{'bin' if self.format == 'binary' else 'txt'}"


@dataclass(frozen=True)
class ImportPlan:
    """Everything about the scene to write except the pixels.

    Attributes:
        crop_size: (h, w) common crop, pixels.
        size: (H, W) written image size (after ``max_size``).
        crop_origins: per view (top, left) of the crop in the original image.
        cams: per view the cam file (K of the written image).
        sfm: per view (M_i, 3) float32 (u, v, depth) in the written image.
        pairs: the pair file.
    """

    crop_size: tuple[int, int]
    size: tuple[int, int]
    crop_origins: list[tuple[int, int]]
    cams: list[CamFile]
    sfm: list[np.ndarray]
    pairs: PairFile = field(default_factory=dict)


def _model_format(root: Path) -> str:
    if not root.is_dir():
        raise InputError(root, "", "no such COLMAP model folder")
    for suffix, name in ((".bin", "binary"), (".txt", "text")):
        if all((root / f"{kind}{suffix}").is_file() for kind in _MODEL_FILES):
            return name
    hint = ""
    for sub in ("sparse", "sparse/0", "0"):
        if (root / sub).is_dir() and any((root / sub / f"cameras{s}").is_file() for s in (".bin", ".txt")):
            hint = f" (the model seems to be in {root / sub})"
            break
    for kind in _MODEL_FILES:
        if not any((root / f"{kind}{suffix}").is_file() for suffix in (".bin", ".txt")):
            raise InputError(root / f"{kind}.bin", kind, f"missing (neither {kind}.bin nor {kind}.txt); a COLMAP "
                                                         f"model needs cameras, images and points3D{hint}")
    raise InputError(root, "", "holds a mix of .bin and .txt model files; give one complete format")


def _intrinsic(camera, source: Path, allow_distortion: bool = False) -> np.ndarray:
    """K of a COLMAP camera in this project's pixel convention (principal point − 0.5); a camera with lens
    distortion is refused unless ``allow_distortion`` (then K holds its focal lengths and principal point)."""
    model = camera.model_name
    params = np.asarray(camera.params, dtype=np.float64)
    if model not in PINHOLE_MODELS and not allow_distortion:
        raise InputError(source, f"camera {camera.camera_id}",
                         f"model {model} has lens distortion; pass --undistort to undistort it with pycolmap "
                         "first, or import the sparse/ and images/ of COLMAP's image_undistorter")
    k = np.asarray(camera.calibration_matrix(), dtype=np.float64)
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if not (np.all(np.isfinite(params)) and fx > 0 and fy > 0):
        raise InputError(source, f"camera {camera.camera_id}", f"bad parameters {params.tolist()}")
    return np.array([[fx, 0.0, cx - 0.5], [0.0, fy, cy - 0.5], [0.0, 0.0, 1.0]])


def _observed_points(image, index_of: dict[int, int]) -> tuple[np.ndarray, int]:
    """(sorted int64 indices of the points ``image`` observes, number of its observations of unknown point ids)."""
    ids = [int(p.point3D_id) for p in image.points2D if p.has_point3D()]
    known = sorted({index_of[pid] for pid in ids if pid in index_of})
    unknown = sum(1 for pid in ids if pid not in index_of)
    return np.asarray(known, dtype=np.int64), unknown


def read_colmap_model(model_dir: str | Path, images_dir: str | Path, *,
                      allow_distortion: bool = False) -> ColmapModel:
    """Read a COLMAP model and locate its images (headers only; no pixel is decoded).

    Args:
        model_dir: folder with ``cameras``, ``images``, ``points3D`` as ``.bin`` or ``.txt``.
        images_dir: folder the COLMAP image names are relative to.
        allow_distortion: take non-pinhole cameras too (to undistort them next) instead of refusing them.

    Returns:
        The :class:`ColmapModel`, views sorted by image name.

    Raises:
        InputError: a missing model file, a model pycolmap cannot read, no registered image, a non-pinhole
            camera, an image file that is missing or whose size differs from its camera's. Observations of point
            ids that points3D lacks are ignored (counted in :attr:`ColmapView.unknown_points`).
    """
    import pycolmap

    root, images_dir = Path(model_dir), Path(images_dir)
    fmt = _model_format(root)
    suffix = ".bin" if fmt == "binary" else ".txt"
    if not images_dir.is_dir():
        raise InputError(images_dir, "", "no such images folder (--images)")
    try:
        reconstruction = pycolmap.Reconstruction()
        (reconstruction.read_binary if fmt == "binary" else reconstruction.read_text)(str(root))
    except Exception as error:  # pycolmap raises ValueError / RuntimeError with C++ messages
        message = " ".join(str(error).split()) or type(error).__name__
        raise InputError(root, "", f"pycolmap cannot read this {fmt} model ({message})") from None
    cameras_file, images_file = root / f"cameras{suffix}", root / f"images{suffix}"
    ids = [int(i) for i in reconstruction.reg_image_ids()]
    if not ids:
        raise InputError(images_file, "", "no registered image in the model")
    # One Python pass over the points (pycolmap exposes them as objects only).
    point_ids, xyz = [], []
    for point_id, point in reconstruction.points3D.items():
        point_ids.append(int(point_id))
        xyz.append(point.xyz)
    index_of = {pid: k for k, pid in enumerate(point_ids)}
    points = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    views = []
    for image_id in sorted(ids, key=lambda i: reconstruction.images[i].name):  # loop over images: file checks
        image = reconstruction.images[image_id]
        camera = reconstruction.cameras[image.camera_id]
        field_name = f"image {image_id} '{image.name}'"
        intrinsic = _intrinsic(camera, cameras_file, allow_distortion)
        path = images_dir / image.name
        if not path.is_file():
            raise InputError(images_file, field_name, f"not found in {images_dir} (expected {path})")
        size = read_image_size(path)
        if size != (int(camera.height), int(camera.width)):
            raise InputError(path, "size", f"is {size[0]}×{size[1]} but its COLMAP camera {camera.camera_id} is "
                                           f"{camera.height}×{camera.width} (images from another undistortion?)")
        extrinsic = np.eye(4)
        pose = image.cam_from_world  # a method since pycolmap 3.12 (poses live in frames), a property before
        extrinsic[:3, :] = np.asarray((pose() if callable(pose) else pose).matrix(), dtype=np.float64)
        observed, unknown = _observed_points(image, index_of)
        views.append(ColmapView(image_id=int(image_id), camera_id=int(image.camera_id), name=str(image.name),
                                model=str(camera.model_name), image_path=path, size=size, intrinsic=intrinsic,
                                extrinsic=extrinsic + 0.0, points=observed, unknown_points=unknown))
    return ColmapModel(root=root, images_dir=images_dir, format=fmt, views=views, points=points)


def _target_size(size: tuple[int, int], max_size: int | None) -> tuple[int, int]:
    """``size`` shrunk so its longer side is at most ``max_size`` (never enlarged; same rounding as infer)."""
    if max_size is None or max(size) <= max_size:
        return size
    scale = max_size / max(size)
    return max(1, round(size[0] * scale)), max(1, round(size[1] * scale))


def _project(points: np.ndarray, extrinsic: np.ndarray, intrinsic: np.ndarray) -> np.ndarray:
    """(M, 3) world points → (M, 3) (u, v, z) through one camera (u, v NaN where z ≤ 0)."""
    cam = points @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    z = cam[:, 2]
    pix = cam @ intrinsic.T
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(z > 0, z, np.nan)
        return np.stack([pix[:, 0] / safe, pix[:, 1] / safe, z], axis=1)


def _depth_range(depth: np.ndarray, config: ColmapImportConfig) -> tuple[float, float]:
    lo, hi = np.percentile(depth.astype(np.float64), DEPTH_PERCENTILES)
    d_min = float(lo) * (1.0 - config.depth_margin)
    d_max = float(hi) * (1.0 + config.depth_margin)
    if d_max <= d_min:  # a single point (or all at one depth) with margin 0
        d_max = d_min * 1.01 + 1e-9
    return d_min, d_max


def pair_scores(points: np.ndarray, obs_view: np.ndarray, obs_point: np.ndarray, centres: np.ndarray,
                theta0: float = 5.0, sigma1: float = 1.0, sigma2: float = 10.0) -> np.ndarray:
    """MVSNet view-selection scores from sparse observations (the same score as
    :func:`ramvsnet.synth.view_selection.view_selection_scores`, without its dense V × P visibility).

    ``score(i, j) = Σ_p G(θ_ij(p))`` over the points p both views observe, θ the triangulation angle at p in
    degrees, G(θ) = exp(−(θ − θ0)² / (2σ1²)) for θ ≤ θ0, else exp(−(θ − θ0)² / (2σ2²)).

    Args:
        points: (P, 3) world points.
        obs_view, obs_point: (O,) int view index and point index of each observation (each pair at most once).
        centres: (V, 3) camera centres.
        theta0, sigma1, sigma2: the piecewise Gaussian's peak (degrees) and widths.

    Returns:
        (V, V) float64 symmetric scores, zero diagonal.
    """
    views = len(centres)
    order = np.lexsort((obs_view, obs_point))
    view, point = obs_view[order], obs_point[order]
    scores = np.zeros(views * views)
    first = np.arange(len(point))
    offset = 1
    # A loop over offsets within a track (at most the longest track); each step pairs every observation with the
    # one `offset` places later on the same point, and the candidates only shrink, so the work is Σ pairs.
    while True:
        first = first[first + offset < len(point)]
        first = first[point[first + offset] == point[first]]
        if not len(first):
            break
        second = first + offset
        p = points[point[first]]
        a, b = centres[view[first]] - p, centres[view[second]] - p
        cos = np.einsum("nc,nc->n", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-24)
        theta = np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0)))
        sigma = np.where(theta <= theta0, sigma1, sigma2)
        gauss = np.exp(-((theta - theta0) ** 2) / (2.0 * sigma**2))
        scores += np.bincount(view[first] * views + view[second], weights=gauss, minlength=views * views)
        scores += np.bincount(view[second] * views + view[first], weights=gauss, minlength=views * views)
        offset += 1
    scores = scores.reshape(views, views)
    np.fill_diagonal(scores, 0.0)
    return scores


def _no_depth_range(model: ColmapModel, view: ColmapView) -> None:
    """Raise the InputError of a view without a usable SfM point (so without a depth range), naming the file at fault:
    points3D when the points the view observes are all missing from it, else the images file."""
    where = f"image {view.image_id} '{view.name}'"
    if not len(view.points) and view.unknown_points:
        raise InputError(model.model_file("points3D"), where,
                         f"holds none of the {view.unknown_points} SfM points this image observes in "
                         f"{model.model_file('images').name}, so it has no depth range; import a model whose points3D "
                         "has its triangulated points (e.g. after COLMAP's point_triangulator)")
    inside = "" if not len(view.points) else " in front of it inside the crop"
    raise InputError(model.model_file("images"), where,
                     f"observes no SfM point{inside}, so it has no depth range; remove it from the model")


def plan_import(model: ColmapModel, config: ColmapImportConfig) -> ImportPlan:
    """Crop, size, cams, sfm points and pairs of the scene to write (no pixel work).

    Raises:
        InputError: a view that observes no SfM point in front of it inside the written image (naming points3D
            when the points it observes are all missing from it).
    """
    from ramvsnet.synth.view_selection import select_sources

    crop = (min(v.size[0] for v in model.views), min(v.size[1] for v in model.views))
    size = _target_size(crop, config.max_size)
    origins, cams, sfm = [], [], []
    obs_view, obs_point = [], []
    for index, view in enumerate(model.views):  # a loop over views, each vectorised over its points
        top, left = (view.size[0] - crop[0]) // 2, (view.size[1] - crop[1]) // 2
        intrinsic = scale_intrinsics_for_resize(crop_intrinsics(view.intrinsic, left, top),
                                                size[1] / crop[1], size[0] / crop[0])
        uvz = _project(model.points[view.points], view.extrinsic, intrinsic)
        inside = ((uvz[:, 2] > 0) & (uvz[:, 0] >= -0.5) & (uvz[:, 0] <= size[1] - 0.5)
                  & (uvz[:, 1] >= -0.5) & (uvz[:, 1] <= size[0] - 0.5))
        if not inside.any():
            _no_depth_range(model, view)
        obs_point.append(view.points[inside])
        obs_view.append(np.full(int(inside.sum()), index, dtype=np.int64))
        d_min, d_max = _depth_range(uvz[inside, 2], config)
        interval = (d_max - d_min) / (config.depth_num - 1)
        origins.append((top, left))
        cams.append(CamFile(view.extrinsic, intrinsic, d_min, interval, config.depth_num, d_max))
        sfm.append(uvz[inside].astype(np.float32))
    unknown = sum(view.unknown_points for view in model.views)
    if unknown:  # only once every view has a depth range: a refused import prints its one line alone
        _log.warning(f"{model.model_file('images')}: {unknown} observations name points that "
                     f"{model.model_file('points3D')} does not hold; they are ignored")
    centres = np.stack([cam.camera_center for cam in cams])
    scores = pair_scores(model.points, np.concatenate(obs_view), np.concatenate(obs_point), centres)
    pairs = select_sources(scores, config.sources)
    return ImportPlan(crop_size=crop, size=size, crop_origins=origins, cams=cams, sfm=sfm, pairs=pairs)


def _write_image(view: ColmapView, origin: tuple[int, int], plan: ImportPlan, stem: Path) -> str:
    """Write one view's image as ``stem`` + suffix; returns the file name written."""
    from ramvsnet.data.transforms import ViewArrays, crop_view, resize_view

    suffix = view.image_path.suffix.lower()
    untouched = view.size == plan.crop_size == plan.size
    if untouched and suffix in _COPY_SUFFIXES:
        target = stem.with_suffix(_COPY_SUFFIXES[suffix])
        shutil.copyfile(view.image_path, target)
        return target.name
    pixels = ViewArrays(image=read_image(view.image_path), intrinsic=view.intrinsic)
    pixels = crop_view(pixels, origin[0], origin[1], *plan.crop_size)
    pixels = resize_view(pixels, *plan.size)
    target = stem.with_suffix(".png")
    write_image(target, pixels.image)
    return target.name


def _scene_json(model: ColmapModel, plan: ImportPlan, config: ColmapImportConfig, files: list[str],
                original: ColmapModel | None = None) -> str:
    """scene.json of an import; ``original``: the distorted model that ``model`` is the undistorted copy of."""
    source = original or model
    views = [{
        "id": f"{index:08d}", "image": f"images/{files[index]}", "colmap_name": view.name,
        "colmap_image_id": view.image_id, "colmap_camera_id": view.camera_id, "camera_model": view.model,
        "original_size": list(view.size), "crop_origin": list(plan.crop_origins[index]),
        "sfm_points": int(len(plan.sfm[index])),
    } for index, view in enumerate(model.views)]
    info = {
        "generator": "colmap import",
        "version": __version__,
        "source": {"model": str(source.root.resolve()), "images": str(source.images_dir.resolve()),
                   "format": source.format},
        "units": "those of the COLMAP model (arbitrary scale unless it was geo-registered)",
        "camera_models": sorted({view.model for view in model.views}),
        "undistortion": None if original is None else {
            "by": undistorter_name(), "camera_models": sorted({view.model for view in original.views}),
            "note": "the images and cameras imported are the undistorted copy (PINHOLE); poses and points as in "
                    "the source"},
        "pixel_convention": "pixel centres at integers: cx, cy = COLMAP's principal point - 0.5",
        "crop": {"size": list(plan.crop_size), "placement": "centred: top = (H - h) // 2, left = (W - w) // 2",
                 "note": "every image cut to the smallest height and width over the views"},
        "resize": {"size": list(plan.size), "max_size": config.max_size,
                   "scale": [plan.size[0] / plan.crop_size[0], plan.size[1] / plan.crop_size[1]],
                   "convention": "half-pixel: c' = s (c + 0.5) - 0.5, cv2 INTER_AREA"},
        "depth_range": {"percentiles": list(DEPTH_PERCENTILES), "margin": config.depth_margin,
                        "rule": "DEPTH_MIN = lo (1 - margin), DEPTH_MAX = hi (1 + margin)",
                        "depth_num": config.depth_num},
        "pair": f"MVSNet view-selection score over shared SfM points (theta0 5 deg, sigma1 1, sigma2 10), "
                f"top {config.sources} sources",
        "sfm": "sfm/<id>.npy: float32 (M, 3) u, v, depth of the SfM points the view observes, in the written "
               "image's pixels (centres at integers) and camera z",
        "names": {view.name: f"{index:08d}" for index, view in enumerate(model.views)},
        "views": views,
    }
    return json.dumps(info, indent=2) + "\n"


def _fill(folder: Path, model: ColmapModel, plan: ImportPlan, config: ColmapImportConfig,
          progress: Progress | None, original: ColmapModel | None = None) -> None:
    for sub in ("images", "cams", "sfm"):
        (folder / sub).mkdir()
    files = []
    for index, view in enumerate(model.views):  # a loop over views: one image decode / write each
        vid = f"{index:08d}"
        files.append(_write_image(view, plan.crop_origins[index], plan, folder / "images" / vid))
        write_cam_file(folder / "cams" / f"{vid}_cam.txt", plan.cams[index])
        np.save(folder / "sfm" / f"{vid}.npy", plan.sfm[index])
        if progress is not None:
            progress(1, len(model.views))
    write_pair_file(folder / "pair.txt", plan.pairs)
    (folder / "scene.json").write_text(_scene_json(model, plan, config, files, original), encoding="utf-8")


def check_destination(out: Path, model_dir: Path, images_dir: Path, overwrite: bool) -> None:
    """Refuse an ``out`` that holds the import's inputs, or exists and is not an empty folder or (with
    ``overwrite``) a scene folder.

    Args:
        out: the scene folder to create.
        model_dir, images_dir: the COLMAP model folder and the images folder (``--images``).
        overwrite: ``--overwrite``: an existing scene folder may be replaced.

    Raises:
        InputError: naming ``out`` and why: it is (or contains) the model or images folder, it is a file, a
            non-empty folder that is no scene folder (a COLMAP project, say), or a scene folder without
            ``overwrite``.
    """
    from ramvsnet.synth.destination import check_scene_destination

    out_real = out.resolve()
    for what, given in (("model folder", model_dir), ("images folder (--images)", images_dir)):
        if Path(given).resolve().is_relative_to(out_real):
            held = "is" if Path(given).resolve() == out_real else "contains"
            raise InputError(out, "", f"{held} the COLMAP {what} {given}, an input of this import; choose an --out "
                                      "outside the COLMAP project")
    check_scene_destination(out, overwrite)  # what synth and sample may replace: a scene folder, with overwrite


def import_colmap(model_dir: str | Path, images_dir: str | Path, out: str | Path,
                  config: ColmapImportConfig | None = None, *, overwrite: bool = False,
                  progress: Progress | None = None) -> Path:
    """Import a COLMAP model as the scene folder ``out``, atomically.

    Everything is checked before anything is written; the scene is built in a staging folder next to ``out`` and
    renamed into place when complete. With ``config.undistort``, a model with non-pinhole cameras is first
    undistorted (:func:`~ramvsnet.importers.undistort.undistort_model`) into that staging folder, and the
    undistorted copy is planned and imported.

    Args:
        model_dir: COLMAP model folder (``cameras``, ``images``, ``points3D``; ``.bin`` or ``.txt``).
        images_dir: folder of the images, named as in the model.
        out: scene folder to create; an existing scene folder is replaced only with ``overwrite``, any other
            non-empty folder never (:func:`check_destination`).
        config: crop/resize, pairs and depth settings (defaults: :class:`ColmapImportConfig`).
        overwrite: replace an existing scene folder at ``out``.
        progress: called as ``progress(1, number of views)`` after each view is written.

    Returns:
        ``out`` as a Path.

    Raises:
        InputError: see :func:`read_colmap_model` and :func:`plan_import`; an ``out`` that holds the inputs, is a
            non-empty folder other than a scene folder, a scene folder (without ``overwrite``), or cannot be
            written.
    """
    from ramvsnet.synth.destination import build_scene_folder

    config = config or ColmapImportConfig()
    config.validate()
    out = Path(out)
    check_destination(out, Path(model_dir), Path(images_dir), overwrite)
    model = read_colmap_model(model_dir, images_dir, allow_distortion=config.undistort)
    if len(model.views) < 2:
        raise InputError(model.model_file("images"), "", f"a scene needs at least two registered images, found "
                                                         f"{len(model.views)}")
    if all(view.model in PINHOLE_MODELS for view in model.views):
        plan = plan_import(model, config)
        return build_scene_folder(out, lambda folder: _fill(folder, model, plan, config, progress),
                                  overwrite=overwrite)

    def fill_undistorted(folder: Path) -> None:  # the copy lives in the staging folder, removed with it
        sparse, images = undistort_model(model.root, model.images_dir, folder.parent / "undistorted")
        pinhole = read_colmap_model(sparse, images)
        _fill(folder, pinhole, plan_import(pinhole, config), config, progress, original=model)

    return build_scene_folder(out, fill_undistorted, overwrite=overwrite)
