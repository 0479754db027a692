"""Run folders from any network's arrays: open a PatchmatchNet, UniMVSNet or MVSFormer run in the workbench.

``ramvsnet view``, ``record``, ``fuse`` and ``eval`` read run folders (docs/FOLDERS.md, :mod:`run_folder`).
:func:`write_run` writes one from plain arrays, so a network of another code base only has to hand over, per
reference view, what it already computes::

    from ramvsnet.inference.foreign_run import ForeignStage, ForeignView, write_run

    views = [ForeignView(view_id=i, image=rgb[i], intrinsics=K[i], extrinsics=E[i], depth=depth[i],
                         confidence=conf[i], sources=pairs[i],
                         stages=[ForeignStage(prob=p, hypotheses=h) for p, h in zip(probs[i], hypos[i])])
             for i in range(len(rgb))]
    write_run("my_run", views, model_name="patchmatchnet")
    # then: ramvsnet fuse my_run && ramvsnet record my_run --out my_run.rrd && ramvsnet view my_run

Conventions (those of the run folder):

* All views share one size (H, W); ``intrinsics`` are for that size; ``extrinsics`` map world to camera
  (OpenCV axes: x right, y down, z forward), in the scene's units, which are also the depths' units.
* Stages are coarse to fine; stage s of S has stride 2^(S−s): its volumes are (D_s, ceil(H / 2^(S−s)),
  ceil(W / 2^(S−s))), the last at (H, W). Stage pixel j sits at full-resolution pixel stride·j. D_s is the same for
  every view. Hypotheses increase along D (nearest plane first).
* ``prob`` sums to 1 over D at every pixel (a softmax); ``distance`` (optional, all stages and views or none) is a
  signed distance in [−1, 1] per hypothesis, positive in front of the surface (RA-MVSNet's S).
* ``depth`` is the network's final depth (0 = none) and ``confidence`` its confidence in [0, 1]. The workbench
  re-computes stage depths from the volumes as the expectation Σ prob · hypotheses (θ-fused when there are
  distance volumes); :func:`write_run` warns when ``depth`` is far from that for the last stage, because the θ
  slider's and the recording's stage maps would then differ from ``depth/``.
* Without distance volumes, θ does not apply: run.json records θ = 1 (every plane kept, the plain expectation),
  ``record`` logs no distance tensors, ``view`` shows no S panels and disables its θ slider, ``fuse --theta`` and
  ``mesh`` refuse with one line.

Every check raises :class:`ramvsnet.errors.InputError` naming the view and the field, before anything is written;
the folder is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ramvsnet import __version__
from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import (
    MAX_HYPOTHESES,
    RUN_JSON,
    RunFolder,
    RunInfo,
    StageVolumes,
    stage_sizes,
    write_volumes,
)
from ramvsnet.io.atomic import atomic_directory, atomic_path
from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.images import write_image
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import write_pfm

_log = logging.getLogger(__name__)

__all__ = ["ForeignStage", "ForeignView", "write_run"]

#: Largest |Σ_D prob − 1| accepted at a pixel (float16 networks included).
PROB_SUM_TOLERANCE = 1e-2
#: ``depth`` counts as "the expectation over the volumes" when at most this share of its pixels differ from it by
#: more than :data:`DEPTH_RTOL` relatively.
DEPTH_RTOL, DEPTH_MISMATCH_SHARE = 1e-3, 0.01


@dataclass
class ForeignStage:
    """One cascade stage of one view, as another network computed it.

    Attributes:
        prob: (D, H_s, W_s) probabilities over the hypotheses, summing to 1 over D (numpy or torch).
        hypotheses: (D, H_s, W_s) hypothesis depths, scene units, increasing along D; a (D,) vector of
            fronto-parallel plane depths is broadcast to every pixel.
        distance: (D, H_s, W_s) signed distance in [−1, 1] per hypothesis (RA-MVSNet's S), or None.
    """

    prob: Any
    hypotheses: Any
    distance: Any = None


@dataclass
class ForeignView:
    """One reference view: the network's outputs for it and the camera they belong to.

    Attributes:
        view_id: the view's id (file names ``00000000``: an integer in [0, 10⁸)).
        image: (H, W, 3) RGB, uint8 or float in [0, 1] ((3, H, W) and gray (H, W) are accepted too).
        intrinsics: (3, 3) K for the (H, W) grid, pixel centres at integer coordinates.
        extrinsics: (4, 4) world→camera ``[[R, t], [0, 0, 0, 1]]``, scene units.
        depth: (H, W) final depth, scene units, 0 where there is none.
        confidence: (H, W) confidence in [0, 1].
        stages: the stages, coarse to fine (see the module docstring for their grids).
        sources: the source views the network used, best first (view ids of this run).
        depth_range: (nearest, farthest) depth for the cam file, or None for :func:`write_run`'s ``depth_range``
            (and failing that, the range of the first stage's hypotheses).
    """

    view_id: int
    image: Any
    intrinsics: Any
    extrinsics: Any
    depth: Any
    confidence: Any
    stages: Sequence[ForeignStage]
    sources: Sequence[int] = field(default_factory=tuple)
    depth_range: tuple[float, float] | None = None


def _array(value: Any, source: str, name: str, dtype: type = np.float64) -> np.ndarray:
    """numpy or torch → a numpy array of ``dtype`` (InputError when it is not numeric)."""
    if hasattr(value, "detach") and hasattr(value, "cpu"):  # a torch tensor, without importing torch
        value = value.detach().cpu()
        value = value.float().numpy() if value.is_floating_point() else value.numpy()
    try:
        array = np.asarray(value)
        if array.dtype.kind not in "biuf":
            raise TypeError(f"dtype {array.dtype}")
        return array.astype(dtype, copy=False)
    except (TypeError, ValueError) as error:
        raise InputError(source, name, f"is not a numeric array ({error})") from None


def _shape(array: np.ndarray, source: str, name: str, shape: tuple[int, ...], what: str) -> None:
    if array.shape != shape:
        raise InputError(source, name, f"has shape {array.shape}, expected {shape} ({what})")


def _finite(array: np.ndarray, source: str, name: str) -> None:
    bad = ~np.isfinite(array)
    if bad.any():
        raise InputError(source, name, f"{int(bad.sum())} NaN or infinite values")


def _image(value: Any, source: str, size: tuple[int, int]) -> np.ndarray:
    image = _array(value, source, "image", np.float64) if not (isinstance(value, np.ndarray)
                                                              and value.dtype == np.uint8) else value
    if image.ndim == 3 and image.shape[0] == 3 and image.shape[2] != 3:
        image = np.moveaxis(image, 0, -1)
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    _shape(image, source, "image", (*size, 3), "RGB at the depth map's size")
    if image.dtype == np.uint8:
        return np.ascontiguousarray(image)
    _finite(image, source, "image")
    if image.min() < 0 or image.max() > 255:
        raise InputError(source, "image", f"values in [{image.min():g}, {image.max():g}]; expected uint8 or float "
                                          "in [0, 1]")
    scale = 255.0 if image.max() <= 1.0 else 1.0  # float in [0, 1], or float holding 0..255
    return np.clip(np.round(image * scale), 0, 255).astype(np.uint8)


def _cameras(view: ForeignView, source: str) -> tuple[np.ndarray, np.ndarray]:
    k = _array(view.intrinsics, source, "intrinsics")
    _shape(k, source, "intrinsics", (3, 3), "K")
    _finite(k, source, "intrinsics")
    if not np.allclose(k[2], [0.0, 0.0, 1.0], atol=1e-6) or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise InputError(source, "intrinsics", "must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    e = _array(view.extrinsics, source, "extrinsics")
    _shape(e, source, "extrinsics", (4, 4), "world→camera")
    _finite(e, source, "extrinsics")
    rot = e[:3, :3]
    if not np.allclose(e[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-3) \
            or np.linalg.det(rot) <= 0:
        raise InputError(source, "extrinsics", "must be [[R, t], [0, 0, 0, 1]] with R a rotation (world→camera; "
                                               "invert a camera→world pose first)")
    return k, e


def _stage(stage: ForeignStage, source: str, index: int, grid: tuple[int, int], planes: int | None
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    name = f"stages[{index}]"
    prob = _array(stage.prob, source, f"{name}.prob", np.float32)
    if prob.ndim != 3:
        raise InputError(source, f"{name}.prob", f"has shape {prob.shape}, expected (D, H_s, W_s)")
    d = prob.shape[0] if planes is None else planes
    _shape(prob, source, f"{name}.prob", (d, *grid), f"D × the grid of stage {index + 1}")
    if d < 1 or d > MAX_HYPOTHESES:
        raise InputError(source, f"{name}.prob", f"has {d} hypotheses; 1 to {MAX_HYPOTHESES} are supported")
    _finite(prob, source, f"{name}.prob")
    if prob.min() < 0:
        raise InputError(source, f"{name}.prob", f"has negative values (min {prob.min():g}); expected a softmax")
    sums = prob.sum(0)
    worst = float(np.abs(sums - 1.0).max())
    if worst > PROB_SUM_TOLERANCE:
        raise InputError(source, f"{name}.prob", f"does not sum to 1 over the hypotheses (off by up to {worst:.3g}); "
                                                 "normalise it over D (softmax)")
    hyp = _array(stage.hypotheses, source, f"{name}.hypotheses", np.float32)
    if hyp.shape == (d,):
        hyp = np.broadcast_to(hyp[:, None, None], prob.shape)
    _shape(hyp, source, f"{name}.hypotheses", prob.shape, "as prob, or (D,) plane depths")
    _finite(hyp, source, f"{name}.hypotheses")
    if hyp.min() <= 0:
        raise InputError(source, f"{name}.hypotheses", f"has depths ≤ 0 (min {hyp.min():g})")
    if d > 1 and (np.diff(hyp, axis=0) < 0).any():
        raise InputError(source, f"{name}.hypotheses", "must increase along D (nearest plane first); flip D of "
                                                       "every volume of the stage (np.flip(volume, 0))")
    distance = None
    if stage.distance is not None:
        distance = _array(stage.distance, source, f"{name}.distance", np.float32)
        _shape(distance, source, f"{name}.distance", prob.shape, "as prob")
        _finite(distance, source, f"{name}.distance")
        if np.abs(distance).max() > 1.0 + 1e-6:
            raise InputError(source, f"{name}.distance", f"has values outside [−1, 1] (max |S| "
                                                         f"{np.abs(distance).max():g}); squash it with tanh")
    return prob, np.ascontiguousarray(hyp), distance


def _depth_mismatch(depth: np.ndarray, prob: np.ndarray, hyp: np.ndarray, distance: np.ndarray | None,
                    theta: float) -> float:
    """Share of the pixels with depth > 0 whose depth is not the (θ-fused) expectation over the volumes."""
    if distance is None:
        fused = (prob * hyp).sum(0) / prob.sum(0)
    else:
        import torch

        from ramvsnet.pointcloud.refusion import refuse_depth

        fused = refuse_depth(torch.from_numpy(prob), torch.from_numpy(distance), torch.from_numpy(hyp),
                             theta).numpy()
    valid = depth > 0
    if not valid.any():
        return 0.0
    off = np.abs(fused[valid] - depth[valid]) > DEPTH_RTOL * depth[valid]
    return float(off.mean())


@dataclass
class _Checked:
    view_id: int
    image: np.ndarray
    cam: CamFile
    depth: np.ndarray
    confidence: np.ndarray
    stages: list[StageVolumes]
    sources: list[int]


def _check_view(view: ForeignView, size: tuple[int, int], planes: list[int] | None, num_stages: int,
                depth_range: tuple[float, float] | None) -> _Checked:
    view_id = view.view_id
    if isinstance(view_id, bool) or not isinstance(view_id, (int, np.integer)) or not 0 <= view_id < 10 ** 8:
        raise InputError(f"view {view_id!r}", "view_id", "must be an integer in [0, 10^8)")
    view_id = int(view_id)
    source = f"view {view_id}"
    depth = _array(view.depth, source, "depth", np.float32)
    _shape(depth, source, "depth", size, "the size of the run's first view")
    _finite(depth, source, "depth")
    if depth.min() < 0:
        raise InputError(source, "depth", f"has negative values (min {depth.min():g}); use 0 for no depth")
    confidence = _array(view.confidence, source, "confidence", np.float32)
    _shape(confidence, source, "confidence", size, "as depth")
    _finite(confidence, source, "confidence")
    if confidence.min() < 0 or confidence.max() > 1:
        raise InputError(source, "confidence", f"values in [{confidence.min():g}, {confidence.max():g}]; expected "
                                               "[0, 1]")
    image = _image(view.image, source, size)
    k, e = _cameras(view, source)
    if len(view.stages) != num_stages:
        raise InputError(source, "stages", f"has {len(view.stages)} stages, the run's first view {num_stages}")
    grids = stage_sizes(size, num_stages)
    stages = []
    for index, (stage, grid) in enumerate(zip(view.stages, grids)):
        prob, hyp, distance = _stage(stage, source, index, grid, None if planes is None else planes[index])
        stages.append(StageVolumes(prob=prob, sdf=distance, hypotheses=hyp))
    near, far = view.depth_range or depth_range or (float(stages[0].hypotheses.min()),
                                                    float(stages[0].hypotheses.max()))
    if not (math.isfinite(near) and math.isfinite(far) and 0 < near < far):
        raise InputError(source, "depth_range", f"must be finite with 0 < nearest < farthest, got ({near}, {far})")
    planes0 = stages[0].prob.shape[0]
    cam = CamFile(e, k, near, (far - near) / max(planes0 - 1, 1), max(planes0, 2), far)
    sources = []
    for src in view.sources:
        if isinstance(src, bool) or not isinstance(src, (int, np.integer)) or int(src) == view_id \
                or int(src) in sources:
            raise InputError(source, "sources", f"{src!r}: sources are distinct view ids other than the view's own")
        sources.append(int(src))
    return _Checked(view_id, image, cam, depth, confidence, stages, sources)


def write_run(out: str | Path, views: Sequence[ForeignView], *, model_name: str,
              depth_range: tuple[float, float] | None = None, theta: float | None = None,
              scene: str | Path | None = None, weights: str | Path | None = None,
              model_config: Mapping[str, Any] | None = None, volume_dtype: str = "float16",
              overwrite: bool = False) -> RunFolder:
    """Write the run folder ``out`` from another network's per-view outputs (see the module docstring).

    Args:
        out: the run folder to create.
        views: the reference views (at least one), all of one size (H, W), with the same number of stages and
            hypotheses per stage.
        model_name: the network's name (run.json ``model``; the workbench's label), e.g. "patchmatchnet".
        depth_range: (nearest, farthest) depth of every view's cam file, scene units, unless a view has its own;
            None: each view's first-stage hypothesis range.
        theta: the θ the network's ``depth`` was fused with, when it has distance volumes; None: 1.0 (every plane
            kept). Without distance volumes θ does not apply and only None or 1.0 are accepted.
        scene: the MVSNet scene folder the views came from (its images full-frame, possibly at another size), so
            ``record`` and ``view`` show GT depth, error and region masks; None: no GT.
        weights: the weights file the network ran (run.json records it and, if it is a file, its SHA-256).
        model_config: anything else worth recording about the network (run.json ``model_config``; the keys
            ``num_hypotheses``, ``distance_branch`` and ``foreign`` are set by this function).
        volume_dtype: "float16" (default; half the size) or "float32" for the probability and distance volumes.
        overwrite: replace an existing run folder at ``out`` (never a folder that is not a run folder).

    Returns:
        The written :class:`RunFolder`.

    Raises:
        InputError: naming the view and the field (``depth``, ``stages[1].prob``, ``extrinsics``, ...) for a wrong
            shape, NaN or infinite values, values out of range, hypotheses that decrease, distance volumes on some
            stages or views only, sources that are not views of the run; or ``out`` existing.
    """
    out = Path(out)
    if out.exists():
        if not overwrite:
            raise InputError(out, "", "already exists; pass overwrite=True to replace it")
        if not out.is_dir() or (any(out.iterdir()) and not (out / RUN_JSON).is_file()):
            raise InputError(out, "", "exists and is not a run folder; refusing to replace it")
    if volume_dtype not in ("float16", "float32"):
        raise InputError("volume_dtype", "", f"must be float16 or float32, got {volume_dtype!r}")
    if not views:
        raise InputError("views", "", "no views to write")
    if not model_name or not isinstance(model_name, str):
        raise InputError("model_name", "", "must name the network, e.g. 'patchmatchnet'")
    first = views[0]
    first_depth = _array(first.depth, f"view {first.view_id}", "depth", np.float32)
    if first_depth.ndim != 2 or min(first_depth.shape) < 1:
        raise InputError(f"view {first.view_id}", "depth", f"has shape {first_depth.shape}, expected (H, W)")
    size = (int(first_depth.shape[0]), int(first_depth.shape[1]))
    if not first.stages:
        raise InputError(f"view {first.view_id}", "stages", "no stages: give at least the last stage's volumes")
    checked = [_check_view(first, size, None, len(first.stages), depth_range)]
    planes = [s.prob.shape[0] for s in checked[0].stages]
    checked += [_check_view(view, size, planes, len(planes), depth_range) for view in views[1:]]

    ids = [c.view_id for c in checked]
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    if repeated:
        raise InputError(f"view {repeated[0]}", "view_id", "appears more than once")
    for c in checked:
        unknown = [s for s in c.sources if s not in ids]
        if unknown:
            raise InputError(f"view {c.view_id}", "sources", f"{unknown} are not views of the run (pair.txt may "
                                                             "only name views written); drop them or add those views")
    with_distance = [(c.view_id, i) for c in checked for i, s in enumerate(c.stages) if s.sdf is not None]
    has_distance = bool(with_distance)
    if has_distance and len(with_distance) != len(checked) * len(planes):
        view_id, index = next((c.view_id, i) for c in checked for i, s in enumerate(c.stages) if s.sdf is None)
        raise InputError(f"view {view_id}", f"stages[{index}].distance",
                         "missing, while other stages have one (give every stage of every view one, or none)")
    if theta is None:
        theta = 1.0
    if not 0.0 < theta <= 1.0:
        raise InputError("theta", "", f"must lie in (0, 1], got {theta}")
    if not has_distance and theta != 1.0:
        raise InputError("theta", "", f"is {theta:g}, but the run has no distance volumes: θ does not apply")
    input_size = size
    scene_text = ""
    if scene is not None:
        from ramvsnet.data.scene_folder import load_scene_folder

        input_size = tuple(load_scene_folder(scene).image_size)
        scene_text = str(Path(scene).resolve())
    weights_text, weights_sha = "", ""
    if weights is not None:
        weights_text = str(weights)
        if Path(weights).is_file():
            from ramvsnet.io.digest import sha256_of

            weights_sha = sha256_of(Path(weights))

    for c in checked:  # the workbench recomputes depth from the volumes: say when that is not the network's depth
        last = c.stages[-1]
        share = _depth_mismatch(c.depth, last.prob, last.hypotheses, last.sdf, theta)
        if share > DEPTH_MISMATCH_SHARE:
            _log.warning(f"view {c.view_id}: depth differs from the {'θ-fused ' if has_distance else ''}expectation "
                         f"over the last stage's volumes at {100 * share:.0f}% of its pixels; the workbench's stage "
                         "maps and θ slider show that expectation, depth/ keeps the network's depth")

    config = {**dict(model_config or {}), "num_hypotheses": planes, "distance_branch": has_distance,
              "foreign": True}
    info = RunInfo(model=model_name, weights=weights_text, weights_sha256=weights_sha, model_config=config,
                   theta=float(theta), num_views=1 + max((len(c.sources) for c in checked), default=0),
                   scene=scene_text, input_size=input_size, size=size, view_ids=ids, package_version=__version__,
                   device="", precision="", save_volumes=True)
    dtype = np.dtype(volume_dtype)
    with atomic_directory(out) as tmp:
        run = RunFolder(tmp)
        for c in checked:  # one view at a time, through the same writers `ramvsnet infer` uses
            write_pfm(run.depth_path(c.view_id), c.depth)
            write_pfm(run.confidence_path(c.view_id), c.confidence)
            write_cam_file(run.cam_path(c.view_id), c.cam)
            write_image(run.image_path(c.view_id), c.image)
            write_volumes(run.volumes_path(c.view_id), c.stages, dtype=dtype)
        pairs = {c.view_id: [(s, float(len(c.sources) - rank)) for rank, s in enumerate(c.sources)] for c in checked}
        write_pair_file(run.pair_path, pairs)
        with atomic_path(tmp / RUN_JSON) as path:
            path.write_text(info.to_json())
    return RunFolder(out)
