"""``ramvsnet mesh RUN``: a mesh from the predicted distance volumes (and the TSDF baseline)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ramvsnet.pipeline.mesh_step import BYTES_PER_VOXEL, TSDF_BYTES_PER_CUBE_VOXEL


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "mesh", help="mesh from the predicted distance volumes (needs infer --save-volumes)",
        description="Integrates every view's last-stage distance volume (S = tanh(dist / τ), τ = run.json's "
                    "sdf_scale_planes hypothesis spacings, 10 by default) into a world voxel grid (per voxel, the "
                    "median of the views' distances, then smoothed over the observed voxels) and extracts the zero "
                    "level set with marching cubes: RUN/mesh.ply. Only pixels that pass the point-cloud fusion's "
                    "consistency checks contribute (as for the TSDF baseline). Also writes the open3d TSDF mesh of "
                    "the fused depth maps as RUN/mesh_tsdf.ply.")
    parser.add_argument("run", type=Path, help="run folder written by `ramvsnet infer --save-volumes`")
    parser.add_argument("--voxel", type=float, help="voxel edge, scene units (default: the median hypothesis "
                        "spacing of the last stage)")
    parser.add_argument("--max-voxels", type=int, default=8_000_000, help="coarsen the grid beyond this many voxels "
                        f"(default 8000000; about {BYTES_PER_VOXEL} bytes of memory each, plus "
                        f"{TSDF_BYTES_PER_CUBE_VOXEL} per voxel of the TSDF baseline's cube of side max(X, Y, Z); "
                        "refused when that exceeds this machine's memory)")
    parser.add_argument("--all-pixels", action="store_true", help="integrate the distances of every pixel, also "
                        "those the fusion rejects")
    parser.add_argument("--aggregate", choices=("median", "mean"), default="median", help="how a voxel's views "
                        "are combined: the median of their distances (default; robust to a view gone wrong there) "
                        "or their mean")
    parser.add_argument("--distance", choices=("network", "depth"), default="network", help="each view's "
                        "distances: the predicted distance volumes (default; ramvsnet runs) or the distance along "
                        "the ray to its depth map on the same hypotheses (any run saved with --save-volumes, "
                        "casmvsnet included; shows what the network's distances add over its depth)")
    parser.add_argument("--smooth", type=float, default=1.1, metavar="SPACINGS", help="σ of a Gaussian "
                        "smoothing of the integrated distances over the observed voxels, in last-stage hypothesis "
                        "spacings (default 1.1; 0 = none)")
    parser.add_argument("--no-tsdf", action="store_true", help="skip the TSDF baseline mesh")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ramvsnet.pipeline import MeshConfig, mesh

    config = MeshConfig(voxel=args.voxel, max_voxels=args.max_voxels, all_pixels=args.all_pixels,
                        tsdf=not args.no_tsdf, progress=not args.quiet, aggregate=args.aggregate,
                        distance=args.distance, smooth=args.smooth)
    result = mesh(args.run, config)
    print(f"wrote {result.path}: {len(result.mesh.vertices)} vertices, {len(result.mesh.faces)} faces "
          f"(grid {result.grid.shape}, voxel {result.grid.voxel:.4g}, smoothed σ {result.smooth_voxels:.3g} voxels)")
    if result.tsdf is not None:
        print(f"wrote {result.tsdf_path}: {len(result.tsdf.vertices)} vertices")
    return 0
