"""Point clouds as PLY files: binary little-endian, float32 x y z and uint8 red green blue per vertex.

Written from one numpy structured buffer (a header, then the vertex records in one ``tofile``): 9.7 M points take a
fraction of a second, where trimesh's exporter took 2.7 s. Read back through trimesh (any PLY).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path

__all__ = ["read_points", "write_points"]


def _ply_header(count: int, with_colors: bool) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", f"element vertex {count}",
             "property float x", "property float y", "property float z"]
    if with_colors:
        lines += ["property uchar red", "property uchar green", "property uchar blue"]
    return ("\n".join([*lines, "end_header"]) + "\n").encode("ascii")


def write_points(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> None:
    """Write (N, 3) points, scene units, with optional (N, 3) uint8 RGB colours, atomically."""
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
        if len(colors) != len(points):
            raise ValueError(f"{len(colors)} colours for {len(points)} points")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    records = np.empty(len(points), dtype=np.dtype(fields))
    records["x"], records["y"], records["z"] = points[:, 0], points[:, 1], points[:, 2]
    if colors is not None:
        records["red"], records["green"], records["blue"] = colors[:, 0], colors[:, 1], colors[:, 2]
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(_ply_header(len(points), colors is not None))
        records.tofile(f)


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
