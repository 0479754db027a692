"""Regenerates docs/mesh_smoothing.png: a run's SDF mesh without and with the grid's smoothing, the TSDF baseline
and the GT mesh, each shaded (|n · ray|) from one of the run's cameras.

    python docs/make_mesh_figure.py SCENE_RUN [--view 0] [--out docs/mesh_smoothing.png]

SCENE_RUN holds ``run/`` (``infer --save-volumes``, ``fuse`` and ``mesh`` done, as ``bench.mesh_quality`` makes
it) and ``scenes/<one scene>/gt/mesh.ply``. The two SDF meshes are integrated here with ``mesh``'s defaults
(``smooth`` 0 and the default σ); the TSDF mesh is the run's ``mesh_tsdf.ply``. Rays are cast with open3d's
``RaycastingScene`` at twice the run's resolution; the PNG is written atomically.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

SCALE = 2


def _shaded(vertices: np.ndarray, faces: np.ndarray, intrinsic: np.ndarray, extrinsic: np.ndarray, height: int,
            width: int, label: str) -> np.ndarray:
    """(H·SCALE, W·SCALE, 3) uint8: the mesh's |cos| between face normal and ray, black where no face is hit."""
    import cv2
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(faces, np.uint32)))
    k = np.asarray(intrinsic, np.float64).copy()
    k[:2] *= SCALE
    rays = scene.create_rays_pinhole(o3d.core.Tensor(k), o3d.core.Tensor(np.asarray(extrinsic, np.float64)),
                                     width * SCALE, height * SCALE)
    hit = scene.cast_rays(rays)
    direction = rays.numpy()[..., 3:]
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    found = np.isfinite(hit["t_hit"].numpy())
    shade = np.abs((hit["primitive_normals"].numpy() * direction).sum(-1))
    grey = np.where(found, 25 + 230 * np.clip(shade, 0, 1), 0).astype(np.uint8)
    image = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    cv2.putText(image, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1, cv2.LINE_AA)
    return image


def main() -> None:
    import cv2
    import trimesh

    from ramvsnet.io.atomic import atomic_path
    from ramvsnet.meshing.smoothing import smooth_distance
    from ramvsnet.meshing.surface import TriangleMesh, extract_surface
    from ramvsnet.pipeline.mesh_step import MeshConfig, integrated_distance, plan_mesh

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene_run", type=Path)
    parser.add_argument("--view", type=int, default=0, help="index of the camera to shade from")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("mesh_smoothing.png"))
    args = parser.parse_args()
    run = args.scene_run / "run"
    scene = next((args.scene_run / "scenes").iterdir())
    config = MeshConfig(tsdf=False, progress=False)
    plan = plan_mesh(run, config)
    grid = integrated_distance(plan, config)  # what `mesh` smooths and extracts
    sigma = plan.smooth_voxels(config.smooth)
    meshes = [("SDF mesh, median only (--smooth 0)", extract_surface(grid)),
              (f"SDF mesh, smoothed (default, sigma {sigma:.2f} voxels)",
               extract_surface(smooth_distance(grid, sigma)))]
    for label, path in (("TSDF baseline", run / "mesh_tsdf.ply"), ("GT", scene / "gt" / "mesh.ply")):
        loaded = trimesh.load(path, process=False)
        meshes.append((label, TriangleMesh(np.asarray(loaded.vertices), np.asarray(loaded.faces))))
    height, width = plan.views.depths.shape[1:]
    tiles = [_shaded(m.vertices, m.faces, plan.views.intrinsics[args.view], plan.views.extrinsics[args.view], height,
                     width, label) for label, m in meshes]
    figure = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
    encoded, png = cv2.imencode(".png", figure)
    if not encoded:
        raise SystemExit(f"cannot encode {args.out}")
    with atomic_path(args.out) as tmp:
        tmp.write_bytes(png.tobytes())
    print(f"wrote {args.out} ({figure.shape[1]}×{figure.shape[0]})")


if __name__ == "__main__":
    main()
