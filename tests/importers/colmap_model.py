"""A synthetic scene written as a COLMAP model through pycolmap, for the import tests.

Each synthetic view becomes one COLMAP image with its own camera (SIMPLE_PINHOLE for even views, PINHOLE for odd
ones; COLMAP's principal point = ours + 0.5), under a name whose sorted order differs from the view order, and with
an image id unrelated to it. Like COLMAP's undistorter the images differ by a pixel in size: view 1 gets an extra
row on top (its principal point moves down by one), view 2 an extra row at the bottom, view 3 loses its last column.
SfM points are pixels of the GT depth maps back-projected into the world; a view observes a point when it projects
inside the image and agrees with that view's GT depth (:func:`ramvsnet.synth.view_selection.point_visibility`);
points seen by fewer than two views are dropped, as COLMAP has none.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ramvsnet.io.cam_file import CamFile, read_cam_file
from ramvsnet.io.images import read_image, write_image
from ramvsnet.io.pfm import read_pfm
from ramvsnet.synth.view_selection import point_visibility

#: Names given to the views, indexed by synthetic view; sorted: view 3, 5, 1, 0, 4, 2, ...
NAMES = ("delta.png", "charlie.png", "foxtrot.png", "alpha.png", "echo.png", "bravo.png", "golf.png", "hotel.png")
#: Per synthetic view: (rows added on top, rows added at the bottom, columns removed on the right).
PERTURB = {1: (1, 0, 0), 2: (0, 1, 0), 3: (0, 0, 1)}


@dataclass(frozen=True)
class ColmapScene:
    """What the test knows about the written model.

    Attributes:
        model: the COLMAP model folder.
        images: the folder of the (perturbed) images.
        cams: the synthetic scene's cams, per synthetic view.
        depths: (V, H, W) the synthetic GT depths.
        pad_top: per view, rows added on top (the principal point moved down by that many).
        sizes: per view, (H, W) of the written image.
        names: per view, its COLMAP image name.
        order: synthetic view of each imported view id (views sorted by name).
        points: (P, 3) the SfM points.
    """

    model: Path
    images: Path
    cams: list[CamFile]
    depths: np.ndarray
    pad_top: list[int]
    sizes: list[tuple[int, int]]
    names: list[str]
    order: list[int]
    points: np.ndarray


def _perturb(image: np.ndarray, view: int) -> np.ndarray:
    top, bottom, right = PERTURB.get(view, (0, 0, 0))
    if top:
        image = np.concatenate([image[:top], image], axis=0)
    if bottom:
        image = np.concatenate([image, image[-bottom:]], axis=0)
    if right:
        image = image[:, : image.shape[1] - right]
    return np.ascontiguousarray(image)


def write_colmap_model(scene: Path, out: Path, text: bool, points_per_view: int = 300, seed: int = 0,
                       camera_model: str | None = None, blind_view: int | None = None) -> ColmapScene:
    """Write ``scene`` (a synthetic scene folder) as a COLMAP model in ``out/model`` and images in ``out/images``.

    Args:
        scene: the synthetic scene folder.
        out: folder to create.
        text: text model (classic layout: cameras, images, points3D only) instead of binary (with rigs, frames).
        points_per_view: GT pixels drawn per view for the SfM points.
        seed: the draw's seed.
        camera_model: force this COLMAP model for every camera (distortion parameters zero).
        blind_view: a synthetic view left out of every track (it observes no SfM point).
    """
    import pycolmap

    views = len(list((scene / "cams").glob("*_cam.txt")))
    cams = [read_cam_file(scene / "cams" / f"{v:08d}_cam.txt") for v in range(views)]
    depths = np.stack([read_pfm(scene / "depths" / f"{v:08d}.pfm") for v in range(views)])
    rng = np.random.default_rng(seed)
    world = []
    for v in range(views):  # GT pixels back-projected
        rows, cols = np.nonzero(depths[v] > 0)
        pick = rng.choice(len(rows), size=points_per_view, replace=False)
        z = depths[v][rows[pick], cols[pick]].astype(np.float64)
        ray = np.linalg.inv(cams[v].intrinsic) @ np.stack([cols[pick], rows[pick], np.ones(points_per_view)])
        cam_pts = ray * z
        e = cams[v].extrinsic
        world.append((e[:3, :3].T @ (cam_pts - e[:3, 3:4])).T)
    points = np.concatenate(world)
    seen = point_visibility(points, depths, np.stack([c.extrinsic for c in cams]),
                            np.stack([c.intrinsic for c in cams]))
    keep = seen.sum(axis=0) >= 2
    points, seen = points[keep], seen[:, keep]
    if blind_view is not None:
        seen[blind_view] = False

    images_dir, model_dir = out / "images", out / "model"
    images_dir.mkdir(parents=True)
    model_dir.mkdir(parents=True)
    rec = pycolmap.Reconstruction()
    pad_top, sizes = [], []
    keypoints: dict[int, np.ndarray] = {}
    for v in range(views):
        image = _perturb(read_image(scene / "images" / f"{v:08d}.png"), v)
        write_image(images_dir / NAMES[v], image)
        top = PERTURB.get(v, (0, 0, 0))[0]
        pad_top.append(top)
        sizes.append((image.shape[0], image.shape[1]))
        k = cams[v].intrinsic
        fx, cx, cy = k[0, 0], k[0, 2] + 0.5, k[1, 2] + top + 0.5
        model = camera_model or ("SIMPLE_PINHOLE" if v % 2 == 0 else "PINHOLE")
        camera = pycolmap.Camera.create_from_model_name(v + 1, model, fx, image.shape[1], image.shape[0])
        camera.principal_point_x, camera.principal_point_y = cx, cy
        if model == "PINHOLE":
            camera.focal_length_y = k[1, 1]
        rec.add_camera_with_trivial_rig(camera)
        e = cams[v].extrinsic
        cam_pts = points @ e[:3, :3].T + e[:3, 3]
        pix = cam_pts @ k.T
        uv = pix[:, :2] / pix[:, 2:3] + np.array([0.5, 0.5 + top])
        keypoints[v] = uv[seen[v]]
        image_id = 100 + 7 * ((v * 5) % views)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(e[:3, :3]), e[:3, 3])
        rec.add_image_with_trivial_frame(pycolmap.Image(name=NAMES[v], keypoints=keypoints[v], camera_id=v + 1,
                                                        image_id=image_id), pose)
    image_ids = [100 + 7 * ((v * 5) % views) for v in range(views)]
    index_in_view = np.cumsum(seen, axis=1) - 1
    for p in range(len(points)):
        track = pycolmap.Track()
        for v in np.nonzero(seen[:, p])[0]:
            track.add_element(image_ids[v], int(index_in_view[v, p]))
        rec.add_point3D(points[p], track)
    if text:
        rec.write_text(str(model_dir))
        for extra in ("rigs.txt", "frames.txt"):
            (model_dir / extra).unlink(missing_ok=True)
    else:
        rec.write_binary(str(model_dir))
    order = sorted(range(views), key=lambda v: NAMES[v])
    return ColmapScene(model=model_dir, images=images_dir, cams=cams, depths=depths, pad_top=pad_top, sizes=sizes,
                       names=[NAMES[v] for v in range(views)], order=order, points=points)
