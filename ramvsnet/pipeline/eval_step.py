"""``evaluate``: a run folder against its scene's ground truth → RUN/metrics.json.

Depth metrics per view and region, and by how many source views see each pixel's GT point (occlusion); for runs
with cached volumes, each stage's own depth and where S alone puts the surface; depth at the SfM points for scenes
with ``sfm/``; point-cloud metrics (DTU and Tanks and Temples protocols) of RUN/points.ply; mesh metrics of
RUN/mesh.ply and RUN/mesh_tsdf.ply; with ``thetas`` a θ ablation (re-fuse, fuse, DTU metrics per θ).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ramvsnet.config_checks import check_field_types
from ramvsnet.errors import InputError

if TYPE_CHECKING:
    from ramvsnet.evaluation.distance_surface import DistanceSurfaceMetrics
    from ramvsnet.evaluation.mesh_metrics import MeshMetrics
    from ramvsnet.evaluation.point_metrics import DtuMetrics, TanksMetrics
    from ramvsnet.evaluation.run_depth import RegionDepthMetrics
    from ramvsnet.evaluation.sfm_metrics import SfmDepthMetrics
    from ramvsnet.evaluation.stage_depth import StageDepthMetrics
    from ramvsnet.evaluation.visibility import VisibilityDepthMetrics
    from ramvsnet.inference.run_folder import RunFolder

__all__ = ["EvalConfig", "EvalResult", "ThetaRow", "evaluate"]

#: The option each field of :class:`EvalConfig` is named by in errors (``progress`` has none).
_EVAL_OPTIONS = {"gt": "--gt", "tau": "--tau", "downsample": "--downsample", "max_dist": "--max-dist",
                 "obs_mask": "--obs-mask", "ground_plane": "--ground-plane", "alignment": "--alignment",
                 "crop": "--crop", "thetas": "--theta"}


@dataclass(frozen=True)
class EvalConfig:
    """Options of :func:`evaluate` (those of ``ramvsnet eval``; the option each field is named after in errors).

    Attributes:
        gt: the scene folder with ground truth, or None for the one run.json names (``--gt``).
        tau: F-score threshold, scene units, finite > 0 (``--tau``).
        downsample: DTU voxel downsampling, scene units, finite ≥ 0 (``--downsample``).
        max_dist: DTU distance cut, scene units, finite > 0 (``--max-dist``).
        obs_mask: DTU's ObsMask .mat (ObsMask, BB, Res) or an .npz with mask (X, Y, Z), origin (3,), resolution
            (``--obs-mask``).
        ground_plane: DTU ground plane (A, B, C, D); GT kept where A·x + B·y + C·z + D > 0 (``--ground-plane``).
        alignment: Tanks and Temples 4×4 alignment text file (``--alignment``).
        crop: Tanks and Temples crop volume .json (``--crop``).
        thetas: θ values in (0, 1] for the ablation (needs RUN/volumes/ and GT points); empty: no ablation
            (``--theta``).
        progress: a progress bar over the θ ablation's values when stderr is a terminal (``--quiet``: off).

    Raises:
        InputError: on construction, for a value the command line refuses or one not of the field's type (a string
            for a number or a path, a number for a list), naming its option.
    """

    gt: Path | None = None
    tau: float = 1.0
    downsample: float = 0.2
    max_dist: float = 20.0
    obs_mask: Path | None = None
    ground_plane: tuple[float, float, float, float] | None = None
    alignment: Path | None = None
    crop: Path | None = None
    thetas: tuple[float, ...] = ()
    progress: bool = False

    def __post_init__(self) -> None:
        check_field_types(self, _EVAL_OPTIONS)
        # written so that NaN fails every test (a comparison with NaN is False)
        for name in ("gt", "obs_mask", "alignment", "crop"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, Path(getattr(self, name)))
        for option, value in (("--tau", self.tau), ("--max-dist", self.max_dist)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(option, "", f"must be a finite distance > 0 (scene units), got {value:g}")
        if not (math.isfinite(self.downsample) and self.downsample >= 0):
            raise InputError("--downsample", "", f"must be a finite voxel size ≥ 0 (scene units), got "
                                                 f"{self.downsample:g}")
        if self.ground_plane is not None:
            plane = np.asarray(self.ground_plane, dtype=np.float64).reshape(-1)
            if plane.size != 4:
                raise InputError("--ground-plane", "", f"needs four numbers A B C D, got {plane.size}")
            if not np.all(np.isfinite(plane)):
                raise InputError("--ground-plane", "", f"A B C D must be finite numbers, got "
                                                       f"{' '.join(f'{v:g}' for v in plane)}")
            if not np.any(plane[:3]):
                raise InputError("--ground-plane", "", "the normal (A, B, C) must not be zero")
            object.__setattr__(self, "ground_plane", tuple(float(v) for v in plane))
        thetas = tuple(float(t) for t in self.thetas)
        if any(not 0 < t <= 1 for t in thetas):
            raise InputError("--theta", "", f"each θ must lie in (0, 1], got {','.join(f'{t:g}' for t in thetas)!r}")
        object.__setattr__(self, "thetas", thetas)


@dataclass(frozen=True)
class ThetaRow:
    """One row of the θ ablation: the DTU metrics of the cloud fused from depths re-fused with ``theta``."""

    theta: float
    points: DtuMetrics


@dataclass(frozen=True)
class EvalResult:
    """What :func:`evaluate` measured; the blocks a run or scene lacks are None.

    Attributes:
        path: RUN/metrics.json (the text of :meth:`to_dict`).
        run: the run folder.
        scene: the GT scene folder.
        depth: depth metrics pooled over the views with GT, per region; None without GT depth.
        stages: per cascade stage, its own depth (the plain expectation over its planes) against GT and the share
            of GT inside its window, for runs with cached volumes (:mod:`ramvsnet.evaluation.stage_depth`).
        distance_surface: where the last stage's S alone puts the surface (its zero crossing) against GT depth,
            for runs with distance volumes (:mod:`ramvsnet.evaluation.distance_surface`).
        visibility: depth error by how many of each reference's source views see its GT point, and over the
            occluded pixels, for scenes with GT depth in the source views (:mod:`ramvsnet.evaluation.visibility`).
        sfm: depth at the scene's SfM points (``import colmap`` scenes).
        points_dtu, points_tanks: RUN/points.ply against GT points (DTU; Tanks and Temples at ``tau``).
        mesh, mesh_tsdf: RUN/mesh.ply and RUN/mesh_tsdf.ply against the GT mesh.
        theta_ablation: one row per θ of ``EvalConfig.thetas``, or None without them.
    """

    path: Path
    run: str
    scene: str
    depth: RegionDepthMetrics | None = None
    stages: tuple[StageDepthMetrics, ...] | None = None
    distance_surface: DistanceSurfaceMetrics | None = None
    visibility: VisibilityDepthMetrics | None = None
    sfm: SfmDepthMetrics | None = None
    points_dtu: DtuMetrics | None = None
    points_tanks: TanksMetrics | None = None
    mesh: MeshMetrics | None = None
    mesh_tsdf: MeshMetrics | None = None
    theta_ablation: tuple[ThetaRow, ...] | None = None

    def raw_dict(self) -> dict[str, Any]:
        """The metrics as nested dicts, blocks that are None left out, non-finite numbers kept as they are."""
        out: dict[str, Any] = {"run": self.run, "scene": self.scene,
                               "depth": {} if self.depth is None else self.depth.as_dict()}
        if self.stages is not None:
            out["stages"] = [stage.as_dict() for stage in self.stages]
        if self.distance_surface is not None:
            out["distance_surface"] = self.distance_surface.as_dict()
        if self.visibility is not None:
            out["visibility"] = self.visibility.as_dict()
        for name in ("sfm", "points_dtu", "points_tanks", "mesh", "mesh_tsdf"):
            value = getattr(self, name)
            if value is not None:
                out[name] = asdict(value)
        if self.theta_ablation is not None:
            out["theta_ablation"] = [{"theta": row.theta, **asdict(row.points)} for row in self.theta_ablation]
        return out

    def to_dict(self) -> dict[str, Any]:
        """The metrics as ``ramvsnet eval`` prints them and RUN/metrics.json holds them: non-finite numbers (an
        undefined mean, e.g. no point within ``max_dist``) as None (JSON null); :attr:`undefined` names them."""
        return _finite_or_none(self.raw_dict())[0]

    @property
    def undefined(self) -> list[str]:
        """Dotted keys (``points_dtu.accuracy``) of the numbers that are not finite, written as null."""
        return _finite_or_none(self.raw_dict())[1]

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON (the text of RUN/metrics.json, without its final newline)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)


def _finite_or_none(value: Any) -> tuple[Any, list[str]]:
    """``value`` with every non-finite float replaced by None (JSON null), and the dotted keys of those floats."""
    replaced: list[str] = []

    def walk(item: Any, key: str) -> Any:
        if isinstance(item, float) and not np.isfinite(item):
            replaced.append(key)
            return None
        if isinstance(item, dict):
            return {k: walk(v, f"{key}.{k}" if key else str(k)) for k, v in item.items()}
        if isinstance(item, (list, tuple)):
            return [walk(v, f"{key}[{i}]") for i, v in enumerate(item)]
        return item

    return walk(value, ""), replaced


def _run_cameras(run: RunFolder, view_ids: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(intrinsic 3×3, extrinsic 4×4 world→camera) of each listed view of ``run``; InputError for a missing cam."""
    cameras = []
    for view in view_ids:
        path = run.cam_path(view)
        if not path.is_file():
            raise InputError(path, "", "missing camera of the run")
        cam = run.read_cam(view)
        cameras.append((cam.intrinsic, cam.extrinsic))
    return cameras


def _check_frame(gt: np.ndarray, cameras: list[tuple[np.ndarray, np.ndarray]], size: tuple[int, int],
                 source: Path) -> None:
    """InputError when almost no GT point lies in front of any camera inside its (H, W) image (another
    unit/frame).

    Loops over the cameras, each vectorised over a sample of at most about 20 000 points.
    """
    sample = gt[:: max(1, len(gt) // 20000)]
    seen = np.zeros(len(sample), dtype=bool)
    h, w = size
    for k, e in cameras:
        cam = sample @ e[:3, :3].T + e[:3, 3]
        z = cam[:, 2]
        pix = cam @ k.T
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = pix[:, 0] / z, pix[:, 1] / z
        seen |= (z > 0) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    if seen.mean() < 0.01:
        raise InputError(source, "", f"only {seen.mean():.1%} of the GT points lie inside any camera's view; "
                                     "is it in another unit or frame?")


def _read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) vertices and (F, 3) faces of the triangle mesh PLY ``path``.

    Raises:
        InputError: naming ``path``: it cannot be read as a PLY, or it holds no faces (a point cloud).
    """
    from ramvsnet.pointcloud.ply import load_ply

    geometry = load_ply(path)
    faces = getattr(geometry, "faces", None)
    if faces is None:
        kind = type(geometry).__name__
        raise InputError(path, "", f"has no faces (it reads as a {kind}); expected a triangle mesh")
    return np.asarray(geometry.vertices), np.asarray(faces)


def evaluate(run: str | os.PathLike[str], config: EvalConfig | None = None) -> EvalResult:
    """Scores the run folder ``run`` against its scene's ground truth and writes RUN/metrics.json.

    The option files (alignment, observability mask, crop) are read and checked before the run folder.

    Raises:
        InputError: a malformed option file; not a run folder; no scene (run.json names none and no ``gt``); a
            scene without any ground truth, or not the run's scene (views, image size or cameras differ; see
            :mod:`ramvsnet.evaluation.gt_match`); GT points in another unit or frame than the cameras; ``thetas``
            without GT points or cached volumes; an unreadable mesh PLY or one without faces (RUN/mesh.ply,
            RUN/mesh_tsdf.ply, the scene's gt/mesh.ply); RUN/metrics.json that cannot be written (a folder, a
            read-only run).
    """
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.evaluation.alignment_file import read_alignment
    from ramvsnet.evaluation.distance_surface import distance_surface_metrics
    from ramvsnet.evaluation.gt_match import check_gt_matches_run, check_scene_has_gt
    from ramvsnet.evaluation.mesh_metrics import mesh_metrics
    from ramvsnet.evaluation.point_metrics import (
        dtu_metrics,
        read_crop_volume,
        read_observability_mask,
        tanks_metrics,
    )
    from ramvsnet.evaluation.run_depth import run_depth_metrics
    from ramvsnet.evaluation.sfm_metrics import has_sfm_points, sfm_depth_metrics
    from ramvsnet.evaluation.stage_depth import stage_depth_metrics
    from ramvsnet.evaluation.visibility import visibility_depth_metrics
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.io.atomic import atomic_path
    from ramvsnet.io.output_path import check_output_file
    from ramvsnet.pointcloud.fusion import fuse_views
    from ramvsnet.pointcloud.ply import read_points
    from ramvsnet.pointcloud.refusion import refuse_view
    from ramvsnet.pointcloud.run_views import load_run_views

    config = EvalConfig() if config is None else config
    alignment = read_alignment(config.alignment) if config.alignment is not None else None
    obs = read_observability_mask(config.obs_mask) if config.obs_mask is not None else None
    crop = read_crop_volume(config.crop) if config.crop is not None else None
    run_folder = RunFolder.open(Path(run))
    check_output_file(run_folder.metrics_path, "RUN")  # before any metric: a folder there, a read-only run
    info = run_folder.info()
    gt_root = config.gt if config.gt is not None else Path(info.scene)
    if not str(gt_root):
        raise InputError(run_folder.root / "run.json", "scene", "no scene recorded; pass --gt SCENE")
    scene = load_scene_folder(gt_root)
    check_scene_has_gt(scene, info)  # before any metric: a scene without GT, or another scene, is one line
    check_gt_matches_run(run_folder, info, scene)
    plane = None if config.ground_plane is None else np.asarray(config.ground_plane, dtype=np.float64)

    blocks: dict[str, Any] = {"depth": run_depth_metrics([(run_folder, scene)])}
    if info.save_volumes:
        blocks["stages"] = stage_depth_metrics([(run_folder, scene)])
        # runs with distance volumes (a casmvsnet run has none: None)
        blocks["distance_surface"] = distance_surface_metrics([(run_folder, scene)])
    blocks["visibility"] = visibility_depth_metrics([(run_folder, scene)])
    if has_sfm_points(scene.root):
        blocks["sfm"] = sfm_depth_metrics([(run_folder, scene)])
    gt_points = read_points(scene.gt_points_path) if scene.gt_points_path is not None else None
    if gt_points is not None:
        _check_frame(gt_points, _run_cameras(run_folder, list(info.view_ids)), tuple(info.size),
                     scene.gt_points_path)
    if gt_points is not None and run_folder.points_path.is_file():
        pred = read_points(run_folder.points_path)
        blocks["points_dtu"] = dtu_metrics(pred, gt_points, obs, plane, config.downsample, config.max_dist)
        blocks["points_tanks"] = tanks_metrics(pred, gt_points, config.tau, alignment=alignment, crop=crop)
    if scene.gt_mesh_path is not None:
        gt_mesh = _read_mesh(scene.gt_mesh_path)
        for name in ("mesh", "mesh_tsdf"):
            path = run_folder.root / f"{name}.ply"
            if path.is_file():
                pred_mesh = _read_mesh(path)
                blocks[name] = mesh_metrics(*pred_mesh, *gt_mesh, max_dist=config.max_dist)
    if config.thetas:
        if gt_points is None:
            raise InputError(gt_root, "gt/points.ply", "the θ ablation needs GT points")
        rows = []
        from tqdm import tqdm

        for theta in tqdm(config.thetas, unit="θ", desc="θ ablation", disable=None if config.progress else True,
                          leave=False):
            refused = load_run_views(run_folder, lambda view, t=theta: refuse_view(run_folder, view, t))
            cloud = fuse_views(refused)
            rows.append(ThetaRow(theta, dtu_metrics(cloud.points.astype(np.float64), gt_points, obs, plane,
                                                    config.downsample, config.max_dist)))
        blocks["theta_ablation"] = tuple(rows)
    result = EvalResult(path=run_folder.metrics_path, run=str(run_folder.root), scene=str(gt_root), **blocks)
    with atomic_path(run_folder.metrics_path) as tmp:
        tmp.write_text(result.to_json() + "\n")
    return result
