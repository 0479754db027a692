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

    Unobserved voxels are filled with +truncation for marching cubes, which would put a false surface wherever an
    observed negative voxel (just behind a surface, at the far end of the views' hypothesis windows) meets an
    unobserved one. So only triangles whose every vertex lies on an edge between two observed voxels are kept, and
    the vertices no kept triangle uses are dropped.

    Returns an empty mesh (0 vertices) when the observed part has no zero crossing.
    """
    from skimage.measure import marching_cubes

    empty = TriangleMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64))
    observed = grid.weight >= min_weight
    values = np.where(observed, grid.distance, grid.truncation).astype(np.float32)
    if min(values.shape) < 2 or not observed.any() or values[observed].min() >= 0 or values[observed].max() <= 0:
        return empty
    verts, faces, _, _ = marching_cubes(values, level=0.0, mask=observed)  # verts in voxel index units
    low = np.clip(np.floor(verts).astype(np.int64), 0, np.array(values.shape) - 1)
    high = np.clip(np.ceil(verts).astype(np.int64), 0, np.array(values.shape) - 1)
    on_observed_edge = observed[tuple(low.T)] & observed[tuple(high.T)]
    faces = faces[on_observed_edge[faces].all(axis=1)]
    if len(faces) == 0:
        return empty
    used, faces = np.unique(faces.reshape(-1), return_inverse=True)
    verts = verts[used] * grid.grid.voxel + grid.grid.origin[None]
    return TriangleMesh(verts.astype(np.float32), faces.reshape(-1, 3).astype(np.int64))


def write_mesh(path: str | Path, mesh: TriangleMesh, colors: np.ndarray | None = None) -> None:
    """Write ``mesh`` as a binary PLY, atomically (optional (N, 3) uint8 vertex colours)."""
    import trimesh

    out = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces, vertex_colors=colors, process=False)
    with atomic_path(path) as tmp:
        out.export(tmp, file_type="ply")
