"""``mesh``: a run folder's distance volumes → RUN/mesh.ply (and the TSDF baseline, RUN/mesh_tsdf.ply)."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from ramvsnet.config_checks import check_field_types
from ramvsnet.errors import InputError

if TYPE_CHECKING:
    from ramvsnet.inference.run_folder import RunFolder, StageVolumes
    from ramvsnet.meshing.distance_integration import Aggregate
    from ramvsnet.meshing.surface import TriangleMesh
    from ramvsnet.meshing.voxel_grid import VoxelGrid
    from ramvsnet.pointcloud.fusion import FusedCloud
    from ramvsnet.pointcloud.run_views import RunViews

__all__ = ["BYTES_PER_VOXEL", "TSDF_BYTES_PER_CUBE_VOXEL", "DistanceSource", "MeshConfig", "MeshPlan", "MeshResult",
           "distance_scales", "integrated_distance", "mesh", "mesh_memory", "plan_mesh", "sdf_scale_planes"]

#: Peak bytes per grid voxel of the distance mesh: the float32 distance and weight, and marching cubes'
#: copies (measured: 1.04 GB at 8.0M voxels, 1.36 GB at 33.5M, so about 13 bytes a voxel over a fixed ~0.9 GB).
BYTES_PER_VOXEL = 16
#: Peak bytes per voxel of the TSDF baseline's open3d cube, max(X, Y, Z)³ voxels (measured: 5.6 GB for 496³).
TSDF_BYTES_PER_CUBE_VOXEL = 48
#: The fixed part: the process, the views' volumes and one chunk of the integration's per-view projections.
BASE_BYTES = 1 << 30
#: The median's extra working memory: every view's values of one chunk, sorted (measured on the 20-view scene: +50
#: MB of peak RSS at 8.0M voxels, +147 MB at 32.6M; capped by distance_integration.MEDIAN_VALUES).
MEDIAN_BYTES = 1 << 28
#: The smoothing's extra peak bytes per voxel: the observed share, the masked and filtered distances and the result,
#: float32 each (:func:`ramvsnet.meshing.smoothing.smooth_distance`).
SMOOTH_BYTES_PER_VOXEL = 16
#: Where :func:`mesh` takes each view's distances from: the predicted distance volumes or the depth map.
DistanceSource = Literal["network", "depth"]
#: The largest ``--smooth`` σ, in hypothesis spacings.
MAX_SMOOTH_SPACINGS = 8.0
#: The option each field of :class:`MeshConfig` is named by in errors (``tsdf``, which ``--no-tsdf`` turns off, and
#: ``progress`` by their field names).
_MESH_OPTIONS = {"voxel": "--voxel", "max_voxels": "--max-voxels", "all_pixels": "--all-pixels",
                 "aggregate": "--aggregate", "distance": "--distance", "smooth": "--smooth"}


def _physical_memory() -> int | None:
    """Bytes of RAM of this machine, or None where the OS does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


@dataclass(frozen=True)
class MeshConfig:
    """Options of :func:`mesh` (those of ``ramvsnet mesh``; the option each field is named after in errors).

    Attributes:
        voxel: voxel edge, scene units, finite > 0, or None for the median hypothesis spacing of the last stage
            (``--voxel``).
        max_voxels: coarsen the grid beyond this many voxels; ≥ 1 and at most what this machine's memory holds at
            :data:`BYTES_PER_VOXEL` each (``--max-voxels``).
        all_pixels: integrate the distances of every pixel, also those the point-cloud fusion rejects
            (``--all-pixels``).
        tsdf: also write the open3d TSDF mesh of the fused depth maps, RUN/mesh_tsdf.ply (``--no-tsdf`` turns it
            off).
        progress: show a progress bar (``--quiet`` turns it off).
        aggregate: ``"median"`` (default) or ``"mean"`` of the views' distances at each voxel
            (:mod:`ramvsnet.meshing.distance_integration`; ``--aggregate``).
        distance: where each view's distances come from (``--distance``): ``"network"`` (default), the run's predicted
            distance volumes (RA-MVSNet); ``"depth"``, the distance along the ray to the view's depth map on the same
            hypotheses (:mod:`ramvsnet.meshing.depth_distance`; any run saved with volumes, CasMVSNet's included).
        smooth: σ of the Gaussian smoothing of the integrated grid over its observed voxels, in last-stage
            hypothesis spacings, 0 ≤ σ ≤ :data:`MAX_SMOOTH_SPACINGS`; 0 = none (:mod:`ramvsnet.meshing.smoothing`;
            ``--smooth``). The default, 1.1, is about 0.7 voxels on the 8M-voxel grid of a 20-view 256×320 scene.

    Raises:
        InputError: on construction, for a value the command line refuses or one not of the field's type (a string
            for a number, a float for a count, a string for a flag), naming its option.
    """

    voxel: float | None = None
    max_voxels: int = 8_000_000
    all_pixels: bool = False
    tsdf: bool = True
    progress: bool = True
    aggregate: Aggregate = "median"
    distance: DistanceSource = "network"
    smooth: float = 1.1

    def __post_init__(self) -> None:
        check_field_types(self, _MESH_OPTIONS)
        if self.voxel is not None and not (math.isfinite(self.voxel) and self.voxel > 0):
            raise InputError("--voxel", "", f"must be a finite voxel edge > 0 (scene units), got {self.voxel:g}")
        if self.aggregate not in ("median", "mean"):
            raise InputError("--aggregate", "", f"must be median or mean, got {self.aggregate!r}")
        if self.distance not in ("network", "depth"):
            raise InputError("--distance", "", f"must be network or depth, got {self.distance!r}")
        if not (math.isfinite(self.smooth) and 0 <= self.smooth <= MAX_SMOOTH_SPACINGS):
            raise InputError("--smooth", "", f"must be a σ from 0 to {MAX_SMOOTH_SPACINGS:g} hypothesis spacings, "
                                             f"got {self.smooth:g}")
        if self.max_voxels < 1:
            raise InputError("--max-voxels", "", f"must be a positive integer, got {self.max_voxels}")
        memory = _physical_memory()
        need = self.max_voxels * BYTES_PER_VOXEL
        if memory is not None and need > memory:
            raise InputError("--max-voxels", "", f"{self.max_voxels} voxels need about {need / 2**30:.4g} GiB, "
                                                 f"more than this machine's {memory / 2**30:.4g} GiB; use at most "
                                                 f"{memory // BYTES_PER_VOXEL}")


@dataclass(frozen=True)
class MeshResult:
    """What :func:`mesh` wrote, and the scales it used.

    Attributes:
        path: RUN/mesh.ply.
        mesh: its vertices (N, 3) and faces (F, 3).
        grid: the voxel grid integrated (origin, voxel edge, shape).
        spacing: the median last-stage hypothesis spacing, scene units.
        truncation: the distance truncation, spacing × planes / 2, scene units.
        sdf_scale_planes: τ in hypothesis spacings (S = tanh(dist / (τ · spacing))), from run.json.
        tsdf_path: RUN/mesh_tsdf.ply, or None when the TSDF baseline was not asked for.
        tsdf: the TSDF baseline mesh, or None.
        smooth_voxels: σ of the grid's smoothing, voxels (``MeshConfig.smooth`` spacings; 0 = none).
    """

    path: Path
    mesh: TriangleMesh
    grid: VoxelGrid
    spacing: float
    truncation: float
    sdf_scale_planes: float
    tsdf_path: Path | None = None
    tsdf: TriangleMesh | None = None
    smooth_voxels: float = 0.0


def sdf_scale_planes(model_config: object, source: str | os.PathLike[str] = "run.json") -> float:
    """τ, run.json's ``model_config.sdf_scale_planes`` (in hypothesis spacings), checked.

    Args:
        model_config: run.json's ``model_config`` (a dict; anything else falls back to the default τ).
        source: the run.json it came from, for the message.

    Returns:
        τ, a finite number > 0; ``ModelConfig``'s default when run.json does not record it.

    Raises:
        InputError: naming ``source`` and ``model_config.sdf_scale_planes``: not a number (text, null, a list),
            not finite, or ≤ 0 (S = tanh(dist / τ) would flip or divide by zero, and the mesh come out wrong).
    """
    from ramvsnet.models.config import ModelConfig

    default = ModelConfig().sdf_scale_planes
    if not isinstance(model_config, dict) or "sdf_scale_planes" not in model_config:
        return default
    value = model_config["sdf_scale_planes"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InputError(source, "model_config.sdf_scale_planes", f"must be a positive number of hypothesis "
                                                                  f"spacings (τ, {default:g} by default), got "
                                                                  f"{_as_json(value)}")
    return float(value)


def _as_json(value: object) -> str:
    """``value`` as run.json spells it (``null``, ``"ten"``), or its repr when it is not JSON."""
    import json

    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def distance_scales(stages: Sequence[StageVolumes], model_config: object,
                    source: str | os.PathLike[str] = "run.json") -> tuple[float, float, float]:
    """(spacing, truncation, τ) of a run's last-stage volumes.

    Args:
        stages: every view's last-stage volumes (``hypotheses`` (D, H, W) depths).
        model_config: run.json's ``model_config`` (a dict; anything else falls back to the default τ).
        source: the run.json ``model_config`` came from, for the message.

    Returns:
        The median hypothesis spacing (scene units), the truncation spacing × D / 2 (scene units) and τ =
        :func:`sdf_scale_planes`.

    Raises:
        InputError: from :func:`sdf_scale_planes`.
    """
    spacing = float(np.median([np.median(s.hypotheses[1] - s.hypotheses[0]) for s in stages]))
    truncation = spacing * stages[0].hypotheses.shape[0] / 2
    return spacing, truncation, sdf_scale_planes(model_config, source)


@dataclass(frozen=True)
class MeshPlan:
    """What :func:`mesh` integrates, known before any voxel is written.

    Attributes:
        run_folder: the run.
        views: its depth maps, images and cameras.
        stages: each view's last-stage hypotheses and, with ``MeshConfig.distance`` "network", its distances
            (no probabilities), in ``views``' order.
        cloud: the point-cloud fusion of ``views`` (the consistency masks and the grid's extent).
        grid: the voxel grid (origin, voxel edge, shape), at most ``MeshConfig.max_voxels`` voxels.
        spacing, truncation, sdf_scale_planes: as in :class:`MeshResult`.
        memory_bytes: :func:`mesh_memory` of ``grid``, with the TSDF cube when ``MeshConfig.tsdf`` and the median's
            chunk when ``MeshConfig.aggregate`` is ``"median"`` and the smoothing's arrays when ``MeshConfig.smooth``.
    """

    run_folder: RunFolder
    views: RunViews
    stages: tuple[StageVolumes, ...]
    cloud: FusedCloud
    grid: VoxelGrid
    spacing: float
    truncation: float
    sdf_scale_planes: float
    memory_bytes: int

    def smooth_voxels(self, smooth: float) -> float:
        """``MeshConfig.smooth`` (hypothesis spacings) as a σ in this grid's voxels."""
        return smooth * self.spacing / self.grid.voxel


def plan_mesh(run: str | os.PathLike[str], config: MeshConfig | None = None) -> MeshPlan:
    """Reads ``run``'s volumes, fuses its depth maps and sizes the voxel grid of :func:`mesh` (no integration).

    Raises:
        InputError: not a run folder, no volumes (infer without ``save_volumes``), no distance volumes with
            ``config.distance`` ``"network"`` (a casmvsnet run), volumes that do not match the depth maps, or
            run.json's ``model_config.sdf_scale_planes`` not a positive number.
    """
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.meshing.voxel_grid import grid_around
    from ramvsnet.pointcloud.fusion import fuse_views
    from ramvsnet.pointcloud.run_views import load_run_views

    config = MeshConfig() if config is None else config
    run_folder = RunFolder.open(Path(run))
    info = run_folder.info()
    run_json = run_folder.root / "run.json"
    sdf_scale_planes(info.model_config, run_json)  # before any volume is read: a bad τ fails at once
    views = load_run_views(run_folder)
    stages = []
    for view in info.view_ids:
        # mesh uses no probabilities, and with --distance depth no S either: neither is decompressed or held
        last = run_folder.read_volumes(view, last_only=True, probabilities=False,
                                       distances=config.distance == "network")[0]
        if last.sdf is None and config.distance == "network":
            raise InputError(run_folder.volumes_path(view), "sdf", "no distance volume (a casmvsnet run?); "
                                                                  "--distance depth meshes its depth maps instead")
        if last.hypotheses.shape[1:] != views.depths.shape[1:] or last.hypotheses.shape[0] < 2:
            raise InputError(run_folder.volumes_path(view), "hypo", f"shape {last.hypotheses.shape} does not match "
                                                                    f"the depth maps {views.depths.shape[1:]}")
        stages.append(last)
    spacing, truncation, scale = distance_scales(stages, info.model_config, run_json)
    cloud = fuse_views(views, progress=False)
    points = cloud.points if len(cloud.points) else _depth_points(views)
    grid = grid_around(points, config.voxel if config.voxel is not None else spacing, 2 * truncation,
                       config.max_voxels)
    return MeshPlan(run_folder=run_folder, views=views, stages=tuple(stages), cloud=cloud, grid=grid,
                    spacing=spacing, truncation=truncation, sdf_scale_planes=scale,
                    memory_bytes=mesh_memory(grid, config.tsdf, config.aggregate, config.smooth > 0))


def integrated_distance(plan: MeshPlan, config: MeshConfig) -> np.ndarray:
    """The (X, Y, Z) float32 distance grid of ``plan.grid`` fused from every view, before smoothing: the network's
    distance volumes, or with ``config.distance`` "depth" those its depth maps imply; only the pixels fusion kept
    unless ``config.all_pixels``; ``config.aggregate`` over the views (``distance_integration.py``)."""
    from ramvsnet.meshing.depth_distance import depth_distance_volumes
    from ramvsnet.meshing.distance_integration import integrate_distance_volumes

    views, cloud = plan.views, plan.cloud
    masks = None if config.all_pixels or not len(cloud.points) else cloud.depths > 0
    stages = list(plan.stages)
    if config.distance == "depth":
        stages = [depth_distance_volumes(stage, depth, plan.sdf_scale_planes)
                  for stage, depth in zip(stages, views.depths)]
        masks = views.depths > 0 if masks is None else masks & (views.depths > 0)
    return integrate_distance_volumes(stages, views.intrinsics, views.extrinsics, plan.grid, plan.truncation,
                                      plan.sdf_scale_planes, progress=config.progress, masks=masks,
                                      aggregate=config.aggregate)


def mesh(run: str | os.PathLike[str], config: MeshConfig | None = None) -> MeshResult:
    """Integrates every view's last-stage distance volume of ``run`` (or, with ``config.distance`` ``"depth"``, the
    distance to its depth map on the same hypotheses) into a world voxel grid, smooths it over the observed voxels
    (``config.smooth``) and writes the zero level set (marching cubes) as RUN/mesh.ply; with ``config.tsdf`` also
    the TSDF mesh as RUN/mesh_tsdf.ply.

    Only pixels that pass the point-cloud fusion's consistency checks contribute (unless ``all_pixels``).

    Raises:
        InputError: what :func:`plan_mesh` raises, a grid whose :func:`mesh_memory` exceeds this machine's
            memory (naming ``--max-voxels``), or no zero crossing inside the grid.
    """
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.io.output_path import check_output_file
    from ramvsnet.meshing.smoothing import smooth_distance
    from ramvsnet.meshing.surface import extract_surface, write_mesh
    from ramvsnet.meshing.tsdf import tsdf_mesh

    config = MeshConfig() if config is None else config
    outputs = RunFolder.open(Path(run))  # before the fusion and the integration: a read-only run, a folder there
    for path in (outputs.mesh_path, outputs.root / "mesh_tsdf.ply") if config.tsdf else (outputs.mesh_path,):
        check_output_file(path, "RUN")
    plan = plan_mesh(run, config)
    run_folder, views, cloud, grid = plan.run_folder, plan.views, plan.cloud, plan.grid
    memory = _physical_memory()
    if memory is not None and plan.memory_bytes > memory:
        raise InputError("--max-voxels", "", f"the {grid.shape[0]}×{grid.shape[1]}×{grid.shape[2]} grid "
                                             f"({grid.voxel:.4g}-unit voxels) needs about "
                                             f"{plan.memory_bytes / 2**30:.4g} GiB, more than this machine's "
                                             f"{memory / 2**30:.4g} GiB; pass a smaller --max-voxels, a larger "
                                             "--voxel, or --no-tsdf")
    smooth_voxels = plan.smooth_voxels(config.smooth)
    distance = smooth_distance(integrated_distance(plan, config), smooth_voxels)
    surface = extract_surface(distance)
    if len(surface.faces) == 0:
        first = run_folder.volumes_path(run_folder.info().view_ids[0])
        coarse = grid.voxel > 2 * plan.truncation  # the surface's band is narrower than one voxel
        hint = (f"; the {grid.voxel:.4g}-unit voxels are coarser than the distance band (±{plan.truncation:.4g}): "
                "pass a smaller --voxel or a larger --max-voxels" if coarse else "")
        raise InputError(first, "sdf", f"the distance volumes have no zero crossing inside the grid; no surface{hint}")
    write_mesh(run_folder.mesh_path, surface)
    tsdf_path, tsdf = None, None
    if config.tsdf:
        tsdf, colors = tsdf_mesh(cloud.depths, views.images, views.intrinsics, views.extrinsics, grid,
                                 plan.truncation)
        tsdf_path = run_folder.root / "mesh_tsdf.ply"
        write_mesh(tsdf_path, tsdf, colors)
    return MeshResult(path=run_folder.mesh_path, mesh=surface, grid=grid, spacing=plan.spacing,
                      truncation=plan.truncation, sdf_scale_planes=plan.sdf_scale_planes, tsdf_path=tsdf_path,
                      tsdf=tsdf, smooth_voxels=smooth_voxels)


def mesh_memory(grid: VoxelGrid, tsdf: bool, aggregate: Aggregate = "median", smooth: bool = True) -> int:
    """Estimated peak bytes of :func:`mesh` on ``grid``: the distance mesh (with the median's chunk of sorted values
    when ``aggregate`` is ``"median"``, and the smoothing's arrays when ``smooth``), plus the TSDF baseline's open3d
    cube (side max(X, Y, Z)) when ``tsdf``."""
    need = BASE_BYTES + BYTES_PER_VOXEL * grid.count + (MEDIAN_BYTES if aggregate == "median" else 0)
    if smooth:
        need += SMOOTH_BYTES_PER_VOXEL * grid.count
    if tsdf:
        need += TSDF_BYTES_PER_CUBE_VOXEL * max(grid.shape) ** 3
    return int(need)


def _depth_points(views: RunViews) -> np.ndarray:
    """(P, 3) float32 world points of every pixel with depth > 0 (when the fusion kept none)."""
    import torch

    from ramvsnet.geometry.projection import depth_to_world

    world = depth_to_world(torch.from_numpy(views.depths).double(), torch.from_numpy(views.intrinsics),
                           torch.from_numpy(views.extrinsics)).numpy()
    return world[views.depths > 0].astype(np.float32)
