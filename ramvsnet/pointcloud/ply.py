"""Point clouds as PLY files, written through trimesh (binary little-endian, float32 xyz, uint8 rgb)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path

__all__ = ["read_points", "write_points"]


def write_points(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> None:
    """Write (N, 3) points, scene units, with optional (N, 3) uint8 RGB colours, atomically."""
    import trimesh

    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    cloud = trimesh.PointCloud(points, colors=None if colors is None else np.asarray(colors, dtype=np.uint8))
    with atomic_path(path) as tmp:
        cloud.export(tmp, file_type="ply")


def load_ply(path: str | Path):
    """The trimesh geometry (PointCloud or Trimesh) of a PLY file, unprocessed; InputError when missing or
    unreadable."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "missing PLY file")
    try:
        return trimesh.load(path, process=False)
    except Exception as error:  # trimesh raises many types for malformed files
        raise InputError(path, "", f"cannot read PLY ({error})") from None


def read_points(path: str | Path) -> np.ndarray:
    """(N, 3) float64 vertices of a PLY file (a point cloud, or a mesh's vertices)."""
    path = Path(path)
    geometry = load_ply(path)
    vertices = np.asarray(getattr(geometry, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(path, "vertex", "no 3D vertices")
    if not np.isfinite(vertices).all():
        raise InputError(path, "vertex", f"{int((~np.isfinite(vertices)).any(axis=1).sum())} non-finite points")
    return vertices
