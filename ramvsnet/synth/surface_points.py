"""Dense GT points on the scene's surface: area-uniform samples, kept where some camera sees them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ramvsnet.synth.layout import SceneGeometry
from ramvsnet.synth.meshes import face_normals

__all__ = ["SurfaceSamples", "sample_surface"]


@dataclass(frozen=True, eq=False)
class SurfaceSamples:
    """Points on the mesh.

    Attributes:
        points: (P, 3) float64 world positions, mm.
        normals: (P, 3) float32 unit shading normals (outward).
        material: (P,) int32 material id.
    """

    points: np.ndarray
    normals: np.ndarray
    material: np.ndarray

    def subset(self, keep: np.ndarray) -> SurfaceSamples:
        """The samples where ``keep`` ((P,) bool or indices) selects."""
        return SurfaceSamples(self.points[keep], self.normals[keep], self.material[keep])


def sample_surface(geometry: SceneGeometry, density_per_mm2: float, rng: np.random.Generator,
                   triangles: np.ndarray | None = None) -> SurfaceSamples:
    """Sample about ``density · area`` points uniformly by area over all triangles (or the selected ones).

    Args:
        geometry: the scene.
        density_per_mm2: points per mm² of surface.
        rng: the source of the triangle choice and barycentrics.
        triangles: (T,) bool, sample only these triangles (None: all; the draws are then as before the option).

    Returns:
        The :class:`SurfaceSamples`.
    """
    _, areas = face_normals(geometry.vertices, geometry.triangles)
    if triangles is not None:
        areas = np.where(triangles, areas, 0.0)
    count = max(1, int(round(density_per_mm2 * float(areas.sum()))))
    tri = rng.choice(len(areas), size=count, p=areas / areas.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)  # uniform barycentrics
    corners = geometry.vertices[geometry.triangles[tri]]  # (P, 3, 3)
    points = np.einsum("pk,pkc->pc", w, corners)
    normals = np.einsum("pk,pkc->pc", w.astype(np.float32), geometry.corner_normals[tri])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return SurfaceSamples(points, normals.astype(np.float32), geometry.triangle_material[tri])
