"""Surface extraction (scikit-image marching cubes) and mesh files (trimesh PLY)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ramvsnet.io.atomic import atomic_path
from ramvsnet.meshing.distance_integration import DistanceGrid

__all__ = ["TriangleMesh", "extract_surface", "write_mesh"]


@dataclass(frozen=True)
class TriangleMesh:
    """vertices: (N, 3) float32 world points, scene units; faces: (F, 3) int64 vertex indices."""

    vertices: np.ndarray
    faces: np.ndarray


def extract_surface(grid: DistanceGrid, min_weight: float = 1.0) -> TriangleMesh:
    """The zero level set of ``grid.distance`` over voxels observed by at least ``min_weight`` views.

    Returns an empty mesh (0 vertices) when the observed part has no zero crossing.
    """
    from skimage.measure import marching_cubes

    observed = grid.weight >= min_weight
    values = np.where(observed, grid.distance, grid.truncation).astype(np.float32)
    if min(values.shape) < 2 or not observed.any() or values[observed].min() >= 0 or values[observed].max() <= 0:
        return TriangleMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64))
    verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(grid.grid.voxel,) * 3, mask=observed)
    verts = verts + grid.grid.origin[None]
    return TriangleMesh(verts.astype(np.float32), faces.astype(np.int64))


def write_mesh(path: str | Path, mesh: TriangleMesh, colors: np.ndarray | None = None) -> None:
    """Write ``mesh`` as a binary PLY, atomically (optional (N, 3) uint8 vertex colours)."""
    import trimesh

    out = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, vertex_colors=colors, process=False)
    with atomic_path(path) as tmp:
        out.export(tmp, file_type="ply")
