"""The import tests' COLMAP model: :func:`ramvsnet.importers.colmap_export.export_colmap` with names whose sorted
order differs from the view order and with the undistorter's one-pixel size differences.

View 1 gets an extra row on top (its principal point moves down by one), view 2 an extra row at the bottom, view 3
loses its last column; 300 GT pixels per view become SfM points, without noise.
"""

from __future__ import annotations

from pathlib import Path

from ramvsnet.importers.colmap_export import ColmapScene, export_colmap

__all__ = ["NAMES", "PERTURB", "ColmapScene", "write_colmap_model"]

#: Names given to the views, indexed by synthetic view; sorted: view 3, 5, 1, 0, 4, 2, ...
NAMES = ("delta.png", "charlie.png", "foxtrot.png", "alpha.png", "echo.png", "bravo.png", "golf.png", "hotel.png")
#: Per synthetic view: (rows added on top, rows added at the bottom, columns removed on the right).
PERTURB = {1: (1, 0, 0), 2: (0, 1, 0), 3: (0, 0, 1)}


def write_colmap_model(scene: Path, out: Path, text: bool, points_per_view: int = 300, seed: int = 0,
                       camera_model: str | None = None, blind_view: int | None = None,
                       radial_distortion: float = 0.0) -> ColmapScene:
    """:func:`export_colmap` of ``scene`` into ``out`` with :data:`NAMES` and :data:`PERTURB`."""
    return export_colmap(scene, out, text=text, points_per_view=points_per_view, seed=seed, names=NAMES,
                         perturb=PERTURB, camera_model=camera_model, blind_view=blind_view,
                         radial_distortion=radial_distortion)
