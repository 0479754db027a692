"""The baseline mesh: open3d TSDF integration of (fused, masked) depth maps with colours."""

from __future__ import annotations

import numpy as np

from ramvsnet.meshing.surface import TriangleMesh
from ramvsnet.meshing.voxel_grid import VoxelGrid

__all__ = ["tsdf_mesh"]


def tsdf_mesh(depths: np.ndarray, images: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray,
              grid: VoxelGrid, truncation: float) -> tuple[TriangleMesh, np.ndarray]:
    """Integrate V depth maps into open3d's uniform TSDF volume over ``grid``'s box and extract its mesh.

    (open3d 0.20's ScalableTSDFVolume returned empty meshes for millimetre scenes in our tests; the uniform
    volume is a cube of side max(extent) at ``grid.voxel`` resolution.)

    Args:
        depths: (V, H, W) float32 depth, scene units, 0 = no depth (e.g. pixels the fusion rejected).
        images: (V, H, W, 3) uint8 RGB.
        intrinsics: (V, 3, 3); extrinsics: (V, 4, 4) world→camera.
        grid: the box and voxel size, scene units; truncation: TSDF truncation, scene units.

    Returns:
        The mesh and its (N, 3) uint8 vertex colours.
    """
    import open3d as o3d

    resolution = int(max(grid.shape))
    volume = o3d.pipelines.integration.UniformTSDFVolume(
        length=float(grid.voxel * resolution), resolution=resolution, sdf_trunc=float(truncation),
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8,
        origin=np.asarray(grid.origin, dtype=np.float64).reshape(3, 1))
    v, h, w = depths.shape
    for i in range(v):  # open3d integrates one frame at a time
        k = intrinsics[i]
        camera = o3d.camera.PinholeCameraIntrinsic(w, h, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]),
                                                   float(k[1, 2]))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(images[i])),
            o3d.geometry.Image(np.ascontiguousarray(depths[i].astype(np.float32))),
            depth_scale=1.0, depth_trunc=float(max(depths[i].max(), 1.0) * 2), convert_rgb_to_intensity=False)
        volume.integrate(rgbd, camera, np.asarray(extrinsics[i], dtype=np.float64))
    mesh = volume.extract_triangle_mesh()
    colors = (np.clip(np.asarray(mesh.vertex_colors), 0, 1) * 255).round().astype(np.uint8)
    return TriangleMesh(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.triangles, np.int64)), colors
