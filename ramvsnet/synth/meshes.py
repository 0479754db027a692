"""Triangle meshes of the synthetic objects, and their shading normals.

Builders return :class:`Part` (vertices in millimetres, object-local frame, z up). Primitives come from open3d's
``TriangleMesh.create_*``; the "blob" is a sphere displaced along its normal by a sum of random sinusoids over
the sphere, which gives smooth bumps and concavities. Shading normals are per triangle corner
(:func:`crease_normals`): vertex normals averaged over the faces around a vertex whose normal is within a crease
angle, so boxes stay flat-shaded while spheres and blobs are smooth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Part",
    "box",
    "blob",
    "cone",
    "crease_normals",
    "cylinder",
    "disc_ground",
    "face_normals",
    "open_cup",
    "sphere",
    "torus",
    "transform_part",
]


@dataclass(frozen=True, eq=False)
class Part:
    """A triangle mesh.

    Attributes:
        vertices: (N, 3) float64 positions, mm.
        triangles: (T, 3) int32 vertex indices, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    triangles: np.ndarray


def _from_o3d(mesh) -> Part:  # noqa: ANN001 - open3d.geometry.TriangleMesh
    return Part(np.asarray(mesh.vertices, dtype=np.float64).copy(),
                np.asarray(mesh.triangles, dtype=np.int32).copy())


def sphere(radius: float, resolution: int = 48) -> Part:
    """Sphere of ``radius`` mm centred at the origin."""
    import open3d as o3d

    return _from_o3d(o3d.geometry.TriangleMesh.create_sphere(radius=radius, resolution=resolution))


def box(width: float, depth: float, height: float) -> Part:
    """Axis-aligned box ``width`` × ``depth`` × ``height`` mm (x, y, z), centred in x and y, base at z = 0."""
    import open3d as o3d

    part = _from_o3d(o3d.geometry.TriangleMesh.create_box(width=width, height=depth, depth=height))
    return Part(part.vertices - np.array([width / 2, depth / 2, 0.0]), part.triangles)


def cylinder(radius: float, height: float, resolution: int = 64) -> Part:
    """Closed cylinder along z, base at z = 0."""
    import open3d as o3d

    part = _from_o3d(o3d.geometry.TriangleMesh.create_cylinder(radius=radius, height=height,
                                                                resolution=resolution, split=4))
    return Part(part.vertices + np.array([0.0, 0.0, height / 2]), part.triangles)


def open_cup(radius: float, height: float, resolution: int = 64) -> Part:
    """A cylinder without its top cap: a thin-walled cup whose inside (a concavity) is visible from above."""
    part = cylinder(radius, height, resolution)
    top = np.isclose(part.vertices[:, 2], height)
    keep = ~np.all(top[part.triangles], axis=1)
    return Part(part.vertices, part.triangles[keep])


def cone(radius: float, height: float, resolution: int = 64) -> Part:
    """Cone along z, base disc of ``radius`` at z = 0, apex at z = ``height``."""
    import open3d as o3d

    return _from_o3d(o3d.geometry.TriangleMesh.create_cone(radius=radius, height=height,
                                                            resolution=resolution, split=4))


def torus(major: float, minor: float) -> Part:
    """Torus in the xy plane centred at the origin: ring radius ``major``, tube radius ``minor``."""
    import open3d as o3d

    return _from_o3d(o3d.geometry.TriangleMesh.create_torus(torus_radius=major, tube_radius=minor,
                                                             radial_resolution=64, tubular_resolution=24))


def blob(radius: float, rng: np.random.Generator, amplitude: float = 0.22, waves: int = 8,
         resolution: int = 64) -> Part:
    """A noise-displaced sphere: ``r(d) = radius · (1 + amplitude · Σ_k a_k sin(ω_k d·e_k + φ_k))``.

    Args:
        radius: base radius, mm.
        rng: source of the random directions e_k, frequencies ω_k ∈ [1.5, 4.5], phases and weights.
        amplitude: relative displacement scale (the weights a_k sum to 1).
        waves: number of sinusoids.
        resolution: sphere tessellation.
    """
    unit = sphere(1.0, resolution)
    dirs = unit.vertices / np.linalg.norm(unit.vertices, axis=1, keepdims=True)
    e = rng.normal(size=(waves, 3))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    omega = rng.uniform(1.5, 4.5, size=waves)
    phase = rng.uniform(0.0, 2 * np.pi, size=waves)
    weight = rng.uniform(0.3, 1.0, size=waves)
    weight /= weight.sum()
    bumps = np.sin((dirs @ e.T) * omega + phase) @ weight  # (N,)
    return Part(dirs * (radius * (1.0 + amplitude * bumps))[:, None], unit.triangles)


def disc_ground(radius: float, rings: int = 32, segments: int = 160) -> tuple[Part, np.ndarray]:
    """Flat disc at z = 0 facing +z, a polar grid of ``rings`` × ``segments`` cells (so regions can be cut).

    Returns:
        The disc, and (T, 2) polar coordinates (radius mm, azimuth rad) of each triangle's grid cell centre
        (both triangles of a cell share it, so regions cut by cell have clean arc and ray edges).
    """
    r = np.linspace(0.0, radius, rings + 1)
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring_xy = np.stack([np.outer(r[1:], np.cos(a)), np.outer(r[1:], np.sin(a))], axis=-1).reshape(-1, 2)
    vertices = np.concatenate([np.zeros((1, 3)), np.c_[ring_xy, np.zeros(len(ring_xy))]])
    idx = 1 + np.arange(rings * segments).reshape(rings, segments)
    nxt = np.roll(idx, -1, axis=1)
    centre = np.stack([np.zeros(segments, dtype=np.int64), idx[0], nxt[0]], axis=1)
    quads_a = np.stack([idx[:-1], idx[1:], nxt[1:]], axis=-1).reshape(-1, 3)
    quads_b = np.stack([idx[:-1], nxt[1:], nxt[:-1]], axis=-1).reshape(-1, 3)
    cell_r = 0.5 * (r[:-1] + r[1:])
    cell_a = a + np.pi / segments
    cells_centre = np.stack([np.full(segments, cell_r[0]), cell_a], axis=1)
    cells_ring = np.stack(np.broadcast_arrays(cell_r[1:, None], cell_a[None, :]), axis=-1).reshape(-1, 2)
    cells = np.concatenate([cells_centre, cells_ring, cells_ring])
    return Part(vertices, np.concatenate([centre, quads_a, quads_b]).astype(np.int32)), cells


def transform_part(part: Part, rotation: np.ndarray, translation: np.ndarray) -> Part:
    """``R · v + t`` for every vertex; rotation (3, 3), translation (3,) mm."""
    return Part(part.vertices @ np.asarray(rotation).T + np.asarray(translation), part.triangles)


def face_normals(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals (T, 3) and face areas (T,) in mm² (degenerate faces get a zero normal)."""
    tri = vertices[triangles]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    return cross / np.maximum(norm, 1e-30)[:, None], 0.5 * norm


def crease_normals(vertices: np.ndarray, triangles: np.ndarray, crease_deg: float = 40.0) -> np.ndarray:
    """Per-corner shading normals with a crease angle.

    The normal of corner (t, k) is the area-weighted mean of the normals of the faces around vertex
    ``triangles[t, k]`` that are within ``crease_deg`` of face t's normal (always including face t).

    Args:
        vertices: (N, 3).
        triangles: (T, 3).
        crease_deg: faces meeting at a larger angle are shaded as separate (flat) faces.

    Returns:
        (T, 3, 3) float32 unit normals: [triangle, corner, xyz].
    """
    normals, areas = face_normals(vertices, triangles)
    t_count = len(triangles)
    corner_vertex = triangles.reshape(-1)  # corner c = 3t + k
    corner_face = np.repeat(np.arange(t_count), 3)
    order = np.argsort(corner_vertex, kind="stable")
    sorted_vertex = corner_vertex[order]
    starts = np.searchsorted(sorted_vertex, np.arange(len(vertices)))
    counts = np.bincount(corner_vertex, minlength=len(vertices))
    # Join every corner with every face around its vertex.
    per_corner = counts[corner_vertex]
    corner_idx = np.repeat(np.arange(3 * t_count), per_corner)
    offsets = np.arange(len(corner_idx)) - np.repeat(np.cumsum(per_corner) - per_corner, per_corner)
    neighbour_face = corner_face[order[starts[corner_vertex[corner_idx]] + offsets]]
    own = normals[corner_face[corner_idx]]
    near = normals[neighbour_face]
    keep = np.einsum("ij,ij->i", own, near) >= np.cos(np.deg2rad(crease_deg))
    weighted = near[keep] * areas[neighbour_face[keep], None]
    summed = np.stack([np.bincount(corner_idx[keep], weights=weighted[:, i], minlength=3 * t_count)
                       for i in range(3)], axis=1)
    length = np.linalg.norm(summed, axis=1, keepdims=True)
    fallback = normals[corner_face]
    out = np.where(length > 1e-30, summed / np.maximum(length, 1e-30), fallback)
    return out.reshape(t_count, 3, 3).astype(np.float32)
