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
                       camera_model: str | None = None, blind_view: int | None = None) -> ColmapScene:
    """:func:`export_colmap` of ``scene`` into ``out`` with :data:`NAMES` and :data:`PERTURB`."""
    return export_colmap(scene, out, text=text, points_per_view=points_per_view, seed=seed, names=NAMES,
                         perturb=PERTURB, camera_model=camera_model, blind_view=blind_view)


def distort_model(colmap: ColmapScene, k1: float) -> None:
    """Give every camera of ``colmap`` (exported with ``camera_model="SIMPLE_RADIAL"``, so with k = 0) the radial
    distortion ``k1``, in place: the images are re-rendered through the distorted camera (each pixel samples the
    pinhole image where COLMAP's model says its ray goes, bilinear) and each keypoint moves to its distorted position.
    """
    import cv2
    import numpy as np
    import pycolmap

    from ramvsnet.io.images import read_image, write_image

    rec = pycolmap.Reconstruction(str(colmap.model))
    pinhole = {cid: np.asarray(cam.params, dtype=np.float64).copy() for cid, cam in rec.cameras.items()}
    for cam in rec.cameras.values():
        assert cam.model_name == "SIMPLE_RADIAL", cam.model_name
        params = np.asarray(cam.params, dtype=np.float64).copy()
        params[3] = k1
        cam.params = params
    for image in rec.images.values():  # a loop over images: one remap each
        cam = rec.cameras[image.camera_id]
        f, cx, cy = pinhole[image.camera_id][:3]
        path = colmap.images / image.name
        sharp = read_image(path)
        h, w = sharp.shape[:2]
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)  # COLMAP pixel centres
        rays = cam.cam_from_img(np.stack([u.ravel(), v.ravel()], axis=1))  # (H·W, 2) undistorted, z = 1
        map_u = (rays[:, 0] * f + cx - 0.5).reshape(h, w).astype(np.float32)  # into the pinhole image's pixels
        map_v = (rays[:, 1] * f + cy - 0.5).reshape(h, w).astype(np.float32)
        write_image(path, cv2.remap(sharp, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT))
        for point in image.points2D:  # references into the image
            ray = np.append((np.asarray(point.xy, dtype=np.float64) - (cx, cy)) / f, 1.0)
            point.xy = cam.img_from_cam(ray)
    rec.write(str(colmap.model))
