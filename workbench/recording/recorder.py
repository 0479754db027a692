"""``record_run``: one Rerun recording (.rrd) of a run folder, with its default blueprint saved in the file.

What is logged, and where, is in :mod:`workbench.recording.layout` and docs/RECORDING.md. Every per-view entity
carries the ``view`` timeline (the view id) and the ``stage`` timeline: stage s for the stage-s volumes and maps,
1 for the camera and image (visible from the first stage on), the last stage for the final depth, confidence and
error. The fused points and the mesh are static (visible on every timeline).

Per-stage depth and confidence are recomputed from the cached volumes exactly as the network computes them
(θ-fusion with the run's θ when there is a distance volume, else the probability-weighted expectation; photometric
confidence around the expected index of the weights used). The loop over views remains (each view's volumes are
read, logged and freed before the next, to bound memory); everything inside is vectorised.

The file is written under a temporary name next to ``out`` and renamed onto it once complete.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import torch
from tqdm import tqdm

from ramvsnet.errors import InputError
from ramvsnet.evaluation.stage_depth import gt_outside_window
from ramvsnet.inference.run_folder import RunFolder, RunInfo, StageVolumes
from ramvsnet.io.atomic import atomic_path
from ramvsnet.models.confidence import expected_index, photometric_confidence
from ramvsnet.models.fusion import FusionRule
from ramvsnet.regions import TEXTURELESS, exclusive_masks
from workbench.recording import layout
from workbench.recording.blueprint import annotation_context, reference_eye, run_blueprint
from workbench.recording.geometry_files import read_mesh_file, read_points_file
from workbench.recording.ground_truth import SceneTruth, ViewTruth, on_stage_grid

__all__ = ["SDF_RANGE", "RecordConfig", "RecordSummary", "missed_classes", "record_run", "stage_maps"]

_DIM_NAMES = ("hypothesis", "height", "width")
#: The value range logged with every distance tensor.
SDF_RANGE = (-1.0, 1.0)


@dataclass(frozen=True)
class RecordConfig:
    """Options of :func:`record_run`.

    Attributes:
        views: record only these reference views (default: every view of the run).
        volume_dtype: "float16" (default: half the size) or "float32" for the probability and distance tensors.
        progress: a progress bar over the views when stderr is a terminal (``record`` unless ``--quiet``).
    """

    views: tuple[int, ...] | None = None
    volume_dtype: str = "float16"
    progress: bool = False


@dataclass(frozen=True)
class RecordSummary:
    """What :func:`record_run` wrote.

    Attributes:
        path: the .rrd file.
        view_ids: the recorded views.
        num_stages: stages per view.
        has_sdf: distance volumes recorded (ramvsnet) or not (casmvsnet).
        has_truth: GT depth (hence error maps) recorded.
        has_points, has_mesh: points.ply / mesh.ply recorded.
        size_bytes: the file's size.
        seconds: wall time of the recording.
        notes: what was left out and why (e.g. no GT).
    """

    path: Path
    view_ids: list[int]
    num_stages: int
    has_sdf: bool
    has_truth: bool
    has_points: bool
    has_mesh: bool
    size_bytes: int
    seconds: float
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class StageMaps:
    """depth (H_s, W_s) float32, scene units; confidence (H_s, W_s) float32 in [0, 1]."""

    depth: np.ndarray
    confidence: np.ndarray
    kept_mass: np.ndarray | None = None


def stage_maps(stage: StageVolumes, theta: float | FusionRule, stage_index: int = -1,
               num_stages: int = 3) -> StageMaps:
    """A stage's depth, confidence and kept mass from its volumes, as the network computes them (see the module
    docstring). ``theta`` is a float (every stage fuses, fallback to all planes) or the run's
    :class:`ramvsnet.models.fusion.FusionRule`; ``stage_index`` is 0-based (−1: the last)."""
    rule = theta if isinstance(theta, FusionRule) else FusionRule(float(theta))
    index = stage_index % num_stages
    prob = torch.from_numpy(np.ascontiguousarray(stage.prob, dtype=np.float32))[None]
    hyp = torch.from_numpy(np.ascontiguousarray(stage.hypotheses, dtype=np.float32))[None]
    kept_mass = None
    dropped = torch.zeros_like(prob[:, 0], dtype=torch.bool)
    if stage.sdf is not None:
        sdf = torch.from_numpy(np.ascontiguousarray(stage.sdf, dtype=np.float32))[None]
        fused = rule.fuse(prob, sdf, index, num_stages)
        weights, dropped, kept_mass = fused.weights, fused.dropped, fused.kept_mass[0].numpy()
    else:
        weights = prob / prob.sum(dim=1, keepdim=True)
    depth = (weights * hyp).sum(dim=1)
    confidence = torch.where(dropped, 0.0, photometric_confidence(prob, expected_index(weights)))
    return StageMaps(depth=depth[0].numpy(), confidence=confidence[0].numpy(), kept_mass=kept_mass)


def _check_views(run: RunFolder, info: RunInfo, views: tuple[int, ...] | None) -> list[int]:
    view_ids = list(info.view_ids)
    if views is not None:
        repeated = sorted({view for view in views if views.count(view) > 1})
        if repeated:
            raise InputError("--only", "", f"view {', '.join(map(str, repeated))} given more than once")
        unknown = [v for v in views if v not in view_ids]
        if unknown:
            raise InputError("--only", "", f"view(s) {unknown} are not in the run (it has {view_ids})")
        view_ids = [v for v in view_ids if v in views]
    if not view_ids:
        raise InputError(run.root / "run.json", "view_ids", "the run has no views")
    missing = [v for v in view_ids if not run.volumes_path(v).is_file()]
    if missing:
        raise InputError(run.volumes_path(missing[0]), "", f"the run has no cached volumes ({len(missing)} of "
                         f"{len(view_ids)} views); re-run `ramvsnet infer {info.scene} --out {run.root} "
                         "--save-volumes --overwrite`")
    return view_ids


def _has_sdf(run: RunFolder, view_ids: list[int]) -> bool:
    """Whether any view has distance volumes, from every view's volume headers (no data read): a hostile or
    inconsistent file fails here, before the recording starts."""
    return any([run.volumes_layout(view).has_sdf for view in view_ids])


def _log_camera(rec: rr.RecordingStream, run: RunFolder, view: int, size: tuple[int, int]) -> None:
    cam = run.read_cam(view)
    extrinsic = np.asarray(cam.extrinsic, dtype=np.float64)
    rotation = extrinsic[:3, :3].T  # camera → world
    translation = -rotation @ extrinsic[:3, 3]
    rec.log(layout.camera(view),
            rr.Transform3D(translation=translation, mat3x3=rotation, relation=rr.TransformRelation.ParentFromChild),
            rr.Pinhole(image_from_camera=np.asarray(cam.intrinsic, dtype=np.float64), resolution=[size[1], size[0]],
                       camera_xyz=rr.ViewCoordinates.RDF))
    if not run.image_path(view).is_file():
        raise InputError(run.image_path(view), "", "missing reference image; re-run `ramvsnet infer`")
    rec.log(layout.camera_child(view, "image"), rr.EncodedImage(path=run.image_path(view)))


def _error(depth: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """|depth − gt| where gt > 0, else 0: (H, W) float32, scene units."""
    return np.where(gt > 0, np.abs(depth - gt), 0.0).astype(np.float32)


def missed_classes(stage: StageVolumes, gt: np.ndarray) -> np.ndarray:
    """(H_s, W_s) uint8: :data:`layout.MISSED_CLASS` where the GT depth ``gt`` (on the stage's grid, 0 = none)
    lies outside the stage's window [d_0, d_{D−1}] (hypotheses (D, H_s, W_s)), else 0."""
    hypotheses = np.asarray(stage.hypotheses)
    return np.where(gt_outside_window(gt, hypotheses[0], hypotheses[-1]), layout.MISSED_CLASS, 0).astype(np.uint8)


def _log_stage(rec: rr.RecordingStream, view: int, stage: StageVolumes, maps: StageMaps, truth: ViewTruth,
               dtype: np.dtype) -> None:
    rec.log(layout.volume(view, "prob"), rr.Tensor(stage.prob.astype(dtype), dim_names=_DIM_NAMES))
    if stage.sdf is not None:
        # S is a tanh output: its range is [−1, 1] whatever one stage's values span, so 0 (the surface) keeps
        # one colour across stages and views.
        rec.log(layout.volume(view, "sdf"), rr.Tensor(stage.sdf.astype(dtype), dim_names=_DIM_NAMES,
                                                      value_range=SDF_RANGE))
    rec.log(layout.volume(view, "depth"), rr.DepthImage(maps.depth, meter=1.0))
    rec.log(layout.volume(view, "confidence"), rr.Image(maps.confidence))
    if maps.kept_mass is not None:
        rec.log(layout.volume(view, "kept_mass"), rr.Image(maps.kept_mass))
    gt = None if truth.depth is None else on_stage_grid(truth.depth, maps.depth.shape)
    if gt is not None:
        rec.log(layout.volume(view, "error"), rr.DepthImage(_error(maps.depth, gt), meter=1.0, colormap="turbo"))
        rec.log(layout.volume(view, "missed"), rr.SegmentationImage(missed_classes(stage, gt)))


def _log_final(rec: rr.RecordingStream, run: RunFolder, view: int, truth: ViewTruth, size: tuple[int, int]) -> None:
    """The view's final depth, confidence (both checked against run.json's ``size``), GT error and region masks."""
    depth = run.read_depth(view, size=size)
    confidence = run.read_confidence(view, size=size)
    rec.log(layout.camera_child(view, "depth"), rr.DepthImage(depth, meter=1.0))
    rec.log(layout.camera_child(view, "confidence"), rr.Image(confidence.astype(np.float32)))
    if truth.depth is not None:
        rec.log(layout.camera_child(view, "gt_depth"), rr.DepthImage(truth.depth, meter=1.0))
        rec.log(layout.camera_child(view, "error"),
                rr.DepthImage(_error(depth, truth.depth), meter=1.0, colormap="turbo"))
    textureless = truth.textureless
    if textureless is not None and truth.boundary is not None:  # the overlap rule: boundary wins
        textureless = exclusive_masks(textureless, truth.boundary)[TEXTURELESS.name]
    for name, mask in (("boundary", truth.boundary), ("textureless", textureless)):
        if mask is not None:
            classes = np.where(mask, layout.REGION_CLASSES[name], 0).astype(np.uint8)
            rec.log(layout.camera_child(view, f"regions/{name}"), rr.SegmentationImage(classes))
    if truth.hidden is not None:
        classes = np.where(truth.hidden > 0, layout.OCCLUDED_CLASS, 0).astype(np.uint8)
        rec.log(layout.camera_child(view, "regions/occluded"), rr.SegmentationImage(classes))


def _free_space(folder: Path) -> str:
    """How much room is left on ``folder``'s file system, in words ("" when that cannot be told)."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return ""
    return f" {free / 2**20:.1f} MiB free there"


def _flush(rec: rr.RecordingStream, out: Path) -> None:
    """Flush the recording to its file; a writer that failed (Rerun's file-writer thread stops on a full disk or any
    other write error) is an :class:`InputError` naming ``out``, so the temporary file is removed behind it."""
    try:
        rec.flush()
    except RuntimeError as error:
        raise InputError(out, "", f"writing the recording failed (disk full?{_free_space(out.parent)}): "
                                  f"{error}") from None


def _log_world(rec: rr.RecordingStream, run: RunFolder) -> tuple[bool, bool]:
    rec.log(layout.WORLD, rr.ViewCoordinates.RDF, static=True)
    rec.log(layout.ANNOTATIONS, annotation_context(), static=True)  # once, for the cameras' and volumes' overlays
    has_points = run.points_path.is_file()
    if has_points:
        points = read_points_file(run.points_path)
        rec.log(layout.POINTS, rr.Points3D(points.positions, colors=points.colors), static=True)
    has_mesh = run.mesh_path.is_file()
    if has_mesh:
        mesh = read_mesh_file(run.mesh_path)
        rec.log(layout.MESH, rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.triangles,
                                       vertex_colors=mesh.colors, vertex_normals=mesh.normals), static=True)
    return has_points, has_mesh


def _log_properties(rec: rr.RecordingStream, run: RunFolder, info: RunInfo) -> None:
    rec.send_recording_name(f"{info.model} run {run.root.resolve().name}")
    rec.send_property("run", rr.AnyValues(
        model=info.model, theta=info.theta, num_views=info.num_views, scene=str(info.scene),
        size=list(info.size), weights=info.weights, weights_sha256=info.weights_sha256,
        package_version=info.package_version, run_folder=str(run.root.resolve()),
    ))


def record_run(run_dir: str | Path, out: str | Path, config: RecordConfig = RecordConfig()) -> RecordSummary:
    """Write the recording of a run folder (written by ``ramvsnet infer --save-volumes``) to ``out``.

    Args:
        run_dir: the run folder.
        out: the .rrd file to write (replaced atomically if it exists).
        config: which views, which volume precision.

    Returns:
        A :class:`RecordSummary`.

    Raises:
        InputError: not a run folder, no cached volumes (says what to re-run), unknown ``--only`` views, a volumes
            file whose headers disagree with each other or with run.json (checked for every view before recording),
            a missing or unreadable depth map, cam file, image, points.ply or mesh.ply, a depth or confidence map
            that is not one channel of run.json's size, repeated ``--only`` views, a write that failed (disk full).

    A run without distance volumes (casmvsnet, or another network's run) records no ``sdf`` tensors and its stage
    depths are the plain expectation; the summary's notes say so.
    """
    start = time.perf_counter()
    if config.volume_dtype not in ("float16", "float32"):
        raise InputError("--volume-dtype", "", f"must be float16 or float32, got {config.volume_dtype!r}")
    dtype = np.dtype(config.volume_dtype)
    run = RunFolder.open(run_dir)
    info = run.info()
    view_ids = _check_views(run, info, config.views)
    has_sdf = _has_sdf(run, view_ids)
    truth = SceneTruth(info)
    notes = [truth.note] if truth.note else []
    if not has_sdf:
        notes.append("no distance volumes (θ does not apply): no sdf tensors")
    out = Path(out)
    has_truth = False
    num_stages = 0
    with atomic_path(out) as tmp:
        rec = rr.RecordingStream(layout.APPLICATION_ID)
        try:
            first = run.read_volumes(view_ids[0])
            eye = reference_eye(run.read_cam(view_ids[0]), run.read_depth(view_ids[0], size=tuple(info.size)))
            rec.save(tmp, default_blueprint=run_blueprint(view_ids, has_sdf, eye))
            _log_properties(rec, run, info)
            has_points, has_mesh = _log_world(rec, run)
            for view in tqdm(view_ids, unit="view", desc="record", disable=None if config.progress else True,
                             leave=False):
                stages, first = (first, None) if first is not None else (run.read_volumes(view), None)
                num_stages = len(stages)
                view_truth = truth.view(view)
                has_truth |= view_truth.depth is not None
                rec.set_time(layout.VIEW, sequence=view)
                rec.set_time(layout.STAGE, sequence=1)
                _log_camera(rec, run, view, tuple(info.size))
                rule = FusionRule.from_config(info.model_config, info.theta)
                for index, stage in enumerate(stages, start=1):
                    rec.set_time(layout.STAGE, sequence=index)
                    maps = stage_maps(stage, rule, index - 1, num_stages)
                    _log_stage(rec, view, stage, maps, view_truth, dtype)
                _log_final(rec, run, view, view_truth, tuple(info.size))
                del stages
            _flush(rec, out)
        finally:
            rec.disconnect()
    one_view = len(info.view_ids) < 2  # fuse and mesh need two views
    if not has_points:
        notes.append(f"no fused points ({run.points_path.name}; "
                     + ("a run of one view has none)" if one_view else "run `ramvsnet fuse`)"))
    if not has_mesh:
        notes.append(f"no mesh ({run.mesh_path.name}; "
                     + ("a run of one view has none)" if one_view else "run `ramvsnet mesh`)"))
    return RecordSummary(path=out, view_ids=view_ids, num_stages=num_stages, has_sdf=has_sdf, has_truth=has_truth,
                         has_points=has_points, has_mesh=has_mesh, size_bytes=out.stat().st_size,
                         seconds=time.perf_counter() - start, notes=notes)
