"""Per-view inference over a scene folder, written as a run folder (docs/FOLDERS.md, ``run_folder.py``).

One reference view at a time (peak memory bounded by one forward pass), sources from pair.txt, best first.
Images whose sides are not multiples of 32 are padded at the bottom and right by edge replication, which leaves the
intrinsics unchanged; every output is cropped back to the image grid (stage s volumes to ceil(H / stride)). With
``max_size`` the views are first resized so their longer side is at most that many pixels (intrinsics rescaled with
the half-pixel convention), and the depth maps are at that resolution. With ``upscale`` F > 1 the network runs on
those images enlarged F times (:func:`ramvsnet.data.transforms.enlarge_view`: network pixel F·j is the run's pixel
j), and every map and stage volume is taken back at every F-th pixel, so the run folder has the same grids,
stage by stage, as a run at F = 1: only the network saw more pixels.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from ramvsnet import __version__
from ramvsnet.data.scene_folder import SceneFolder
from ramvsnet.data.transforms import ViewArrays, enlarge_view, resize_view
from ramvsnet.errors import InputError
from ramvsnet.inference.background_writer import BackgroundWriter
from ramvsnet.inference.config import InferenceConfig
from ramvsnet.inference.edge_merge import RunMaps, depth_edges, merge_at_edges, merge_volumes_at_edges
from ramvsnet.inference.feature_reuse import FeatureReuse, cache_capacity, reference_order
from ramvsnet.inference.planes import (
    MAX_PLANES,
    default_planes,
    longest_side_for_planes,
    scene_epipolar_lengths,
    stage1_planes_needed,
)
from ramvsnet.inference.run_folder import RunFolder, RunInfo, StageVolumes, write_volumes
from ramvsnet.io.atomic import atomic_path
from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.digest import sha256_of
from ramvsnet.io.images import write_image
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import write_pfm
from ramvsnet.models.cascade import SIZE_MULTIPLE, STAGE_STRIDES, CascadeMVSNet, ViewFeatures
from ramvsnet.models.execution import ExecutionPlan
from ramvsnet.models.outputs import MVSOutput

__all__ = ["InferenceConfig", "infer_scene", "sha256_of"]

_log = logging.getLogger(__name__)


def _target_size(size: tuple[int, int], max_size: int | None) -> tuple[int, int]:
    if max_size is None or max(size) <= max_size:
        return size
    scale = max_size / max(size)
    return max(1, round(size[0] * scale)), max(1, round(size[1] * scale))


class _ViewCache:
    """Loads each view once (image resized to the run's size, intrinsics adjusted), enlarges it once per factor the
    network sees it at, and keeps both until no later forward uses the view; views recur as sources of many
    references, and a run with ``upscale_at="edges"`` sees each at two factors."""

    def __init__(self, scene: SceneFolder, size: tuple[int, int]) -> None:
        self.scene = scene
        self.size = size
        self._views: dict[int, dict[int, ViewArrays]] = {}

    def _load(self, view_id: int) -> dict[int, ViewArrays]:
        if view_id not in self._views:
            view = self.scene.views[view_id]
            arrays = resize_view(ViewArrays(image=view.load_image(), intrinsic=np.asarray(view.cam.intrinsic)),
                                 *self.size)
            self._views[view_id] = {1: arrays}
        return self._views[view_id]

    def get(self, view_id: int, upscale: int = 1) -> ViewArrays:
        """The view as the network sees it: the run's size times ``upscale``."""
        factors = self._load(view_id)
        if upscale not in factors:
            factors[upscale] = enlarge_view(factors[1], upscale)
        return factors[upscale]

    def run_view(self, view_id: int) -> ViewArrays:
        """The view at the run's size (the image and intrinsics the run folder stores)."""
        return self._load(view_id)[1]

    def drop(self, view_id: int) -> None:
        """Forgets a view that no later forward uses (a large capture's images need not all stay in memory)."""
        self._views.pop(view_id, None)

    def __len__(self) -> int:
        return len(self._views)


class _FeatureCache:
    """Each view's :meth:`~ramvsnet.models.cascade.CascadeMVSNet.view_features`, kept for the later forwards
    that use it (``feature_reuse.py``: what to keep); exactly the features a forward would compute itself."""

    def __init__(self, model: CascadeMVSNet, views: _ViewCache, reuse: FeatureReuse, upscale: int = 1) -> None:
        self.model = model
        self.views = views
        self.reuse = reuse
        self.upscale = upscale
        self._features: dict[int, ViewFeatures] = {}

    def get(self, view_ids: list[int], step: int, plan: ExecutionPlan, device: torch.device) -> list[ViewFeatures]:
        """The features of ``view_ids`` for forward ``step``; afterwards keeps only what later forwards need."""
        for view_id in view_ids:
            if view_id not in self._features:
                image = _padded_images([self.views.get(view_id, self.upscale)]).to(device)
                self._features[view_id] = self.model.view_features(image, plan)
        out = [self._features[v] for v in view_ids]
        for view_id in self.reuse.evictions(list(self._features), step):
            del self._features[view_id]
        return out


def _warn_capped_planes(scene: SceneFolder, size: tuple[int, int], needed: int | None, upscale: int = 1) -> None:
    """One warning where the default N₁ is cut to :data:`MAX_PLANES`: stage 1 then samples the depth range more
    coarsely than the weights were trained at (``planes.py``), and a smaller ``--max-size`` would keep the step.
    ``size`` is the network's (the run's times ``upscale``)."""
    if needed is None or needed <= MAX_PLANES:
        return
    longest = max(SIZE_MULTIPLE, longest_side_for_planes(max(size), needed) // upscale)
    _log.warning(f"{scene.root}: at {size[0]}×{size[1]} stage 1 needs {needed} planes to keep the trained "
                 f"spacing and gets {MAX_PLANES} ({needed / MAX_PLANES:.1f}× coarser); --max-size {longest} keeps "
                 f"the trained spacing, --planes sets the counts")


def padded_size(size: tuple[int, int]) -> tuple[int, int]:
    """(H, W) rounded up to the network's multiple of 32."""
    return (math.ceil(size[0] / SIZE_MULTIPLE) * SIZE_MULTIPLE, math.ceil(size[1] / SIZE_MULTIPLE) * SIZE_MULTIPLE)


def pad_images(images: torch.Tensor) -> torch.Tensor:
    """(V, 3, H, W) → (V, 3, Hp, Wp) padded at the bottom and right by edge replication (intrinsics unchanged)."""
    height, width = images.shape[-2:]
    target = padded_size((height, width))
    if (height, width) == target:
        return images
    return F.pad(images, (0, target[1] - width, 0, target[0] - height), mode="replicate")


def _padded_images(views: list[ViewArrays]) -> torch.Tensor:
    """(V, 3, Hp, Wp) RGB in [0, 1], padded to the network's multiple."""
    return pad_images(torch.from_numpy(np.stack([v.image for v in views])).permute(0, 3, 1, 2).float() / 255.0)


def _padded_batch(views: list[ViewArrays], cams: list[CamFile]) -> tuple[torch.Tensor, ...]:
    """Stacks views into (1, V, 3, Hp, Wp) images, (1, V, 3, 3) intrinsics and (1, V, 4, 4) extrinsics."""
    images = _padded_images(views)
    intrinsics = torch.from_numpy(np.stack([v.intrinsic for v in views])).float()
    extrinsics = torch.from_numpy(np.stack([c.extrinsic for c in cams])).float()
    return images[None], intrinsics[None], extrinsics[None]


def stage_volumes(output: MVSOutput, size: tuple[int, int], dtype: torch.dtype = torch.float32, step: int = 1
                  ) -> list[StageVolumes]:
    """The first batch item's per-stage volumes as numpy, cropped to the image grid of ``size`` (stage s to
    ceil(H / stride) × ceil(W / stride)), then every ``step``-th pixel of it (an upscaled forward back on the
    run's stage grids): probabilities and distances in ``dtype`` (float32, or float16 as :func:`write_volumes`
    stores them: torch's cast, vectorised and threaded), hypotheses in float32."""
    volumes = []
    for stage, stride in zip(output.stages, STAGE_STRIDES):
        h, w = math.ceil(size[0] / stride), math.ceil(size[1] / stride)
        sdf = stage.distance_volume
        volumes.append(StageVolumes(
            prob=stage.prob_volume[0, :, :h:step, :w:step].to(dtype).cpu().numpy(),
            sdf=None if sdf is None else sdf[0, :, :h:step, :w:step].to(dtype).cpu().numpy(),
            hypotheses=stage.hypotheses[0, :, :h:step, :w:step].float().cpu().numpy(),
        ))
    return volumes


def on_run_grid(network_map: torch.Tensor, size: tuple[int, int], upscale: int = 1) -> np.ndarray:
    """The first batch item of a (B, H', W') network map (padded, ``upscale`` times the run) at the run's (H, W)
    ``size``: its every ``upscale``-th pixel, cropped to the image grid, float32 on the CPU."""
    height, width = size[0] * upscale, size[1] * upscale
    return network_map[0, :height:upscale, :width:upscale].float().cpu().numpy()


def final_maps(output: MVSOutput, size: tuple[int, int], upscale: int = 1) -> RunMaps:
    """The first batch item's final maps on the run's (H, W) ``size`` (CPU copies); the forward ran at ``upscale``
    times it, and its every ``upscale``-th pixel is the run's."""
    final = output.final
    return RunMaps(depth=on_run_grid(final.depth, size, upscale),
                   confidence=on_run_grid(final.confidence, size, upscale),
                   kept_mass=None if final.kept_mass is None else on_run_grid(final.kept_mass, size, upscale))


def _view_writes(run: RunFolder, view_id: int, maps: RunMaps, volumes: list[StageVolumes] | None, cam: CamFile,
                 view: ViewArrays) -> Callable[[], None]:
    """The writes of one reference view's outputs, as a job for :class:`BackgroundWriter`.

    ``maps`` are on the run's grid, ``volumes`` (or None) on the run's stage grids, float16 as
    :func:`write_volumes` stores them, and ``view`` is the reference at the run's size; the job holds what it
    writes and nothing else of the forward."""
    cam_file = CamFile(cam.extrinsic, view.intrinsic, cam.depth_min, cam.depth_interval, cam.depth_num,
                       cam.depth_max)

    def job() -> None:
        write_pfm(run.depth_path(view_id), maps.depth)
        write_pfm(run.confidence_path(view_id), maps.confidence)
        if maps.kept_mass is not None:
            write_pfm(run.kept_mass_path(view_id), maps.kept_mass)
        write_cam_file(run.cam_path(view_id), cam_file)
        write_image(run.image_path(view_id), view.image)
        if volumes is not None:
            write_volumes(run.volumes_path(view_id), volumes)

    return job


@dataclass
class _Pass:
    """One forward per reference view at one enlargement: its cached features and its plane counts (the images
    come from the run's one :class:`_ViewCache`). A run has one pass, or two with ``upscale_at="edges"`` (the
    plain one first)."""

    upscale: int
    planes: tuple[int, int, int]
    features: _FeatureCache


def _pass_planes(scene: SceneFolder, model: CascadeMVSNet, config: InferenceConfig, size: tuple[int, int],
                 upscale: int) -> tuple[int, int, int]:
    """The plane counts of a forward at ``upscale`` times the run's ``size``: ``--planes``, or the default for the
    epipolar lengths the network sees there (with the capped-planes warning)."""
    if config.planes is not None:
        return tuple(config.planes)
    network_size = (size[0] * upscale, size[1] * upscale)
    scale = network_size[1] / scene.image_size[1]  # the step the network sees, in its own pixels
    lengths = scene_epipolar_lengths(scene, scale)
    _warn_capped_planes(scene, network_size, stage1_planes_needed(config.card, lengths), upscale)
    return tuple(default_planes(model.config.num_hypotheses, config.card, lengths))


def _effective_precision(model: CascadeMVSNet, device: torch.device) -> str:
    """The precision the convolutions actually ran in under inference mode."""
    with torch.inference_mode():
        return "bf16" if model._use_bf16(device) else "fp32"


def infer_scene(scene: SceneFolder, model: CascadeMVSNet, weights: Path, out: Path, config: InferenceConfig,
                model_name: str) -> RunInfo:
    """Runs ``model`` on every reference view of ``scene`` and writes the run folder ``out``.

    Args:
        scene: the validated scene.
        model: the network; this sets its eval mode, ``inference_precision``, ``stage_memory_mb``, its plane counts
            and, when the config names them, ``config.fusion_stages`` (they stay set after the call).
        weights: the weights file the model was loaded from (recorded with its sha256).
        out: the run folder to fill (an empty, usually temporary, folder).
        config: the run's options.
        model_name: "ramvsnet" or "casmvsnet", for run.json.

    Returns:
        The RunInfo written to ``out/run.json``.
    """
    model.eval()
    model.inference_precision = config.precision  # type: ignore[assignment]
    model.stage_memory_mb = config.stage_memory_mb
    if config.fusion_stages is not None:
        model.config = replace(model.config, fusion_stages=config.fusion_stages)
    if config.fusion_fallback is not None:
        model.config = replace(model.config, fusion_fallback=config.fusion_fallback)
    if config.min_kept_mass is not None:
        model.config = replace(model.config, fusion_min_kept_mass=config.min_kept_mass)
    device = next(model.parameters()).device
    size = _target_size(scene.image_size, config.max_size)
    factors = (1, config.upscale) if config.upscale_at == "edges" else (config.upscale,)
    pass_planes = [_pass_planes(scene, model, config, size, factor) for factor in factors]
    theta = model.config.theta if config.theta is None else config.theta
    references = list(config.views) if config.views is not None else scene.view_ids
    for view_id in references:
        if view_id not in scene.views:
            raise InputError(scene.root / "pair.txt", f"view {view_id}", "is not a view of this scene")

    view_sets = {}
    for view_id in references:
        sources = [src for src, _ in scene.pairs[view_id]][: config.num_views - 1]
        if not sources:
            raise InputError(scene.root / "pair.txt", f"view {view_id}", "has no source views")
        view_sets[view_id] = [view_id, *sources]
    order = reference_order(view_sets, references)

    run = RunFolder(out)
    reuse = FeatureReuse([view_sets[r] for r in order], cache_capacity(config.num_views, config.stage_memory_mb))
    views = _ViewCache(scene, size)
    passes = [_Pass(factor, planes, _FeatureCache(model, views, reuse, factor))
              for factor, planes in zip(factors, pass_planes)]
    timings = {"forward_s": 0.0, "write_s": 0.0}
    start = time.perf_counter()
    with BackgroundWriter() as writer:
        for step, view_id in enumerate(tqdm(order, desc="infer", unit="view", disable=not config.progress)):
            ids = view_sets[view_id]
            cams = [scene.views[i].cam for i in ids]
            depth_min, depth_max = cams[0].depth_range
            maps, volumes = [], []
            for forward in passes:
                model.config = replace(model.config, num_hypotheses=forward.planes)
                images, intrinsics, extrinsics = _padded_batch([views.get(i, forward.upscale) for i in ids], cams)
                tick = time.perf_counter()
                with torch.inference_mode():
                    plan = model.execution_plan(device)
                    output = model(images.to(device), intrinsics.to(device), extrinsics.to(device),
                                   torch.tensor([depth_min], device=device),
                                   torch.tensor([depth_max], device=device), theta=theta, plan=plan,
                                   features=forward.features.get(ids, step, plan, device))
                timings["forward_s"] += time.perf_counter() - tick
                maps.append(final_maps(output, size, forward.upscale))
                if config.save_volumes:  # float16: as write_volumes stores
                    volumes.append(stage_volumes(output, (size[0] * forward.upscale, size[1] * forward.upscale),
                                                 torch.float16, step=forward.upscale))
                del output
            final, stored = maps[0], volumes[0] if volumes else None
            if len(passes) == 2:
                edges = depth_edges(maps[0].depth)
                final = merge_at_edges(maps[0], maps[1], edges)
                stored = merge_volumes_at_edges(volumes[0], volumes[1], edges) if volumes else None
            writer.submit(_view_writes(run, view_id, final, stored, cams[0], views.run_view(view_id)))
            for done in ids:
                if reuse.next_use(done, step) == float("inf"):
                    views.drop(done)
    model.config = replace(model.config, num_hypotheses=passes[0].planes)
    timings["write_s"] = writer.write_s
    timings["write_wait_s"] = writer.wait_s
    write_pair_file(run.pair_path, {v: scene.pairs[v] for v in scene.view_ids})
    timings["total_s"] = time.perf_counter() - start
    timings["forward_s_per_view"] = timings["forward_s"] / max(1, len(references))

    info = RunInfo(
        model=model_name, weights=str(weights), weights_sha256=sha256_of(weights),
        model_config=asdict(model.config), theta=float(theta), num_views=config.num_views,
        scene=str(Path(scene.root).resolve()),  # absolute: eval finds the scene from any working folder
        input_size=scene.image_size, size=size, view_ids=references, timings_s=timings,
        package_version=__version__, torch_version=torch.__version__, device=str(device),
        precision=_effective_precision(model, device),
        save_volumes=config.save_volumes, stage_memory_mb=config.stage_memory_mb, upscale=config.upscale,
        upscale_at=config.upscale_at,
    )
    with atomic_path(out / "run.json") as tmp:
        tmp.write_text(info.to_json())
    return info
