"""``ramvsnet mesh RUN``: a mesh from the predicted distance volumes (and the TSDF baseline)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ramvsnet.pointcloud.run_views import RunViews

#: Rough peak bytes per voxel while integrating (float64 centres, sums, counts and per-view projections).
BYTES_PER_VOXEL = 128


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "mesh", help="mesh from the predicted distance volumes (needs infer --save-volumes)",
        description="Integrates every view's last-stage distance volume (S = tanh(dist / τ), τ = 10 hypothesis "
                    "spacings) into a world voxel grid and extracts the zero level set with marching cubes: "
                    "RUN/mesh.ply. Only pixels that pass the point-cloud fusion's consistency checks contribute "
                    "(as for the TSDF baseline). Also writes the open3d TSDF mesh of the fused depth maps as "
                    "RUN/mesh_tsdf.ply.")
    parser.add_argument("run", type=Path, help="run folder written by `ramvsnet infer --save-volumes`")
    parser.add_argument("--voxel", type=float, help="voxel edge, scene units (default: the median hypothesis "
                        "spacing of the last stage)")
    parser.add_argument("--max-voxels", type=int, default=8_000_000, help="coarsen the grid beyond this many voxels "
                        f"(default 8000000; about {BYTES_PER_VOXEL} bytes of memory each, so at most what this "
                        "machine's memory holds)")
    parser.add_argument("--all-pixels", action="store_true", help="integrate the distances of every pixel, also "
                        "those the fusion rejects")
    parser.add_argument("--no-tsdf", action="store_true", help="skip the TSDF baseline mesh")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _physical_memory() -> int | None:
    """Bytes of RAM of this machine, or None where the OS does not say."""
    import os

    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def check_options(args: argparse.Namespace) -> None:
    """Refuse impossible options before any file is read.

    Raises:
        InputError: ``--voxel`` not a finite number > 0; ``--max-voxels`` < 1 or more voxels than this machine's
            memory holds.
    """
    import math

    from ramvsnet.errors import InputError

    if args.voxel is not None and not (math.isfinite(args.voxel) and args.voxel > 0):
        raise InputError("--voxel", "", f"must be a finite voxel edge > 0 (scene units), got {args.voxel:g}")
    if args.max_voxels < 1:
        raise InputError("--max-voxels", "", f"must be a positive integer, got {args.max_voxels}")
    memory = _physical_memory()
    need = args.max_voxels * BYTES_PER_VOXEL
    if memory is not None and need > memory:
        raise InputError("--max-voxels", "", f"{args.max_voxels} voxels need about {need / 2**30:.4g} GiB, more "
                                             f"than this machine's {memory / 2**30:.4g} GiB; use at most "
                                             f"{memory // BYTES_PER_VOXEL}")


def run(args: argparse.Namespace) -> int:
    from ramvsnet.cli.fuse_command import short_warnings
    from ramvsnet.errors import InputError
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.meshing.distance_integration import integrate_distance_volumes
    from ramvsnet.meshing.surface import extract_surface, write_mesh
    from ramvsnet.meshing.tsdf import tsdf_mesh
    from ramvsnet.meshing.voxel_grid import grid_around
    from ramvsnet.pointcloud.fusion import fuse_views
    from ramvsnet.pointcloud.run_views import load_run_views

    short_warnings()
    check_options(args)
    run_folder = RunFolder.open(args.run)
    info = run_folder.info()
    views = load_run_views(run_folder)
    stages = []
    for view in info.view_ids:
        last = run_folder.read_volumes(view, last_only=True)[0]
        if last.sdf is None:
            raise InputError(run_folder.volumes_path(view), "sdf", "no distance volume (a casmvsnet run?); mesh "
                                                                  "needs a ramvsnet run")
        if last.sdf.shape[1:] != views.depths.shape[1:] or last.sdf.shape[0] < 2:
            raise InputError(run_folder.volumes_path(view), "sdf", f"shape {last.sdf.shape} does not match the "
                                                                   f"depth maps {views.depths.shape[1:]}")
        stages.append(last)
    spacing = float(np.median([np.median(s.hypotheses[1] - s.hypotheses[0]) for s in stages]))
    planes = stages[0].sdf.shape[0]
    truncation = spacing * planes / 2
    scale = float(info.model_config.get("sdf_scale_planes", 10.0)) if isinstance(info.model_config, dict) else 10.0
    cloud = fuse_views(views, progress=False)
    points = cloud.points if len(cloud.points) else _depth_points(views)
    grid = grid_around(points, args.voxel if args.voxel is not None else spacing, 2 * truncation, args.max_voxels)
    masks = None if args.all_pixels or not len(cloud.points) else cloud.depths > 0
    distance = integrate_distance_volumes(stages, views.intrinsics, views.extrinsics, grid, truncation, scale,
                                          progress=not args.quiet, masks=masks)
    mesh = extract_surface(distance)
    if len(mesh.faces) == 0:
        raise InputError(run_folder.volumes_path(info.view_ids[0]), "sdf", "the distance volumes have no zero "
                                                                           "crossing inside the grid; no surface")
    write_mesh(run_folder.mesh_path, mesh)
    print(f"wrote {run_folder.mesh_path}: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces "
          f"(grid {grid.shape}, voxel {grid.voxel:.4g})")
    if not args.no_tsdf:
        tsdf, colors = tsdf_mesh(cloud.depths, views.images, views.intrinsics, views.extrinsics, grid, truncation)
        path = run_folder.root / "mesh_tsdf.ply"
        write_mesh(path, tsdf, colors)
        print(f"wrote {path}: {len(tsdf.vertices)} vertices")
    return 0


def _depth_points(views: RunViews) -> np.ndarray:
    import torch

    from ramvsnet.geometry.projection import backproject, camera_to_world

    depth = torch.from_numpy(views.depths).double()
    cam = backproject(depth, torch.from_numpy(views.intrinsics)).reshape(len(depth), 3, -1)
    world = camera_to_world(cam, torch.from_numpy(views.extrinsics)).permute(0, 2, 1).numpy()
    return world[views.depths.reshape(len(depth), -1) > 0].astype(np.float32)
