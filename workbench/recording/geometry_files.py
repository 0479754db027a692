"""Reading a run's fused points (points.ply) and mesh (mesh.ply) for the recorder, through trimesh."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.pointcloud.ply import load_ply

__all__ = ["MeshData", "PointData", "read_mesh_file", "read_points_file"]


@dataclass(frozen=True)
class PointData:
    """positions (N, 3) float32, scene units; colors (N, 3) uint8 RGB or None."""

    positions: np.ndarray
    colors: np.ndarray | None


@dataclass(frozen=True)
class MeshData:
    """vertices (N, 3) float32, scene units; triangles (M, 3) uint32; colors (N, 3) uint8 or None;
    normals (N, 3) float32."""

    vertices: np.ndarray
    triangles: np.ndarray
    colors: np.ndarray | None
    normals: np.ndarray


def _rgb(colors: object, count: int) -> np.ndarray | None:
    array = None if colors is None else np.asarray(colors)
    if array is None or array.ndim != 2 or array.shape[0] != count or array.shape[1] < 3:
        return None
    return np.ascontiguousarray(array[:, :3], dtype=np.uint8)


def read_points_file(path: Path) -> PointData:
    """The vertices (and colours) of a PLY point cloud; a mesh's vertices are accepted too."""
    geometry = load_ply(path)
    positions = np.asarray(getattr(geometry, "vertices", np.zeros((0, 3))), dtype=np.float32)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise InputError(path, "vertex", "no 3D vertices")
    colors = getattr(geometry, "colors", None)
    if colors is None and hasattr(geometry, "visual"):
        colors = getattr(geometry.visual, "vertex_colors", None)
    return PointData(positions, _rgb(colors, len(positions)))


def read_mesh_file(path: Path) -> MeshData:
    """Vertices, triangles, vertex colours and normals of a PLY triangle mesh."""
    geometry = load_ply(path)
    faces = np.asarray(getattr(geometry, "faces", np.zeros((0, 3))))
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError(path, "face", "no triangles (is this a point cloud?)")
    vertices = np.asarray(geometry.vertices, dtype=np.float32)
    colors = None
    visual = getattr(geometry, "visual", None)
    if visual is not None and getattr(visual, "kind", None) == "vertex":
        colors = _rgb(visual.vertex_colors, len(vertices))
    normals = np.asarray(geometry.vertex_normals, dtype=np.float32)  # from the file, else area-weighted face normals
    return MeshData(vertices, faces.astype(np.uint32), colors, normals)
