"""A synthetic scene folder written as a COLMAP sparse model with its images: input for ``ramvsnet import colmap``
whose every number is known (tests, benchmarks of depth at SfM points).

:func:`export_colmap` writes::

    OUT/images/<name>        each synthetic view's image (``names``; default 00000000.png, ...), optionally
                             perturbed in size as COLMAP's undistorter does (``perturb``)
    OUT/model/               cameras, images, points3D (.bin, with COLMAP ≥ 3.12's rigs and frames; or .txt, the
                             classic three files only)

Cameras: one per view (camera id v + 1), SIMPLE_PINHOLE for even views and PINHOLE for odd ones unless
``camera_model`` forces one (an unequal fx, fy always gets PINHOLE); the pose is the cam file's extrinsic
(world→camera = COLMAP's cam_from_world). **COLMAP's principal point = ours + 0.5** (its pixel centres sit at +0.5,
ours at integers; docs/ARCHITECTURE.md), plus the rows ``perturb`` adds on top. Image ids are unrelated to the view
order: ``100 + 7·((V − v) mod V)``.

SfM points are pixels of the GT depth maps back-projected into the world (``points_per_view`` drawn per view). A
view observes a point when it projects inside the image and agrees with that view's GT depth
(:func:`ramvsnet.synth.view_selection.point_visibility`); points observed by fewer than two views are dropped, as
COLMAP has none. Each observation's keypoint is the exact projection of the GT point (COLMAP pixels). With
``point_noise_px`` > 0 the stored 3D point then moves by isotropic Gaussian noise whose standard deviation per axis is
that many pixels at the point's depth in the view it was drawn from (σ = px · z / fx): triangulation noise with
unchanged tracks and keypoints, as COLMAP's would be. The default 0 keeps every point exact.

With ``radial_distortion`` k ≠ 0 every camera is ``SIMPLE_RADIAL`` with that k (a phone's or a compact camera's
lens is k ≈ ±0.02–0.2 in COLMAP's normalised units), each image is re-rendered through that lens (every pixel
samples the pinhole image where COLMAP's camera model says its ray goes, bilinear, borders reflected) and each
keypoint is the distorted projection: a capture as COLMAP's mapper leaves it, for ``import colmap --undistort``.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ramvsnet.io.cam_file import CamFile, read_cam_file
from ramvsnet.io.images import read_image, write_image
from ramvsnet.io.pfm import read_pfm
from ramvsnet.synth.view_selection import point_visibility

__all__ = ["ColmapScene", "export_colmap", "perturb_image"]


@dataclass(frozen=True)
class ColmapScene:
    """What the exporter knows about the model it wrote.

    Attributes:
        model: the COLMAP model folder (``OUT/model``).
        images: the folder of the (perturbed) images (``OUT/images``).
        cams: the synthetic scene's cams, per synthetic view.
        depths: (V, H, W) float32 the synthetic GT depths.
        pad_top: per view, rows added on top (the principal point moved down by that many).
        sizes: per view, (H, W) of the written image.
        names: per view, its COLMAP image name.
        order: synthetic view of each imported view id (``import colmap`` numbers views by sorted name).
        points: (P, 3) float64 the SfM points as written (noisy when ``point_noise_px`` > 0), world, scene units.
        exact_points: (P, 3) float64 the same points before the noise (the GT surface points).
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
    exact_points: np.ndarray


def _through_lens(image: np.ndarray, camera, pinhole: np.ndarray) -> np.ndarray:
    """``image`` (H, W, C) of a pinhole camera (f, cx, cy in COLMAP's pixels, ``pinhole``) as the distorted
    ``camera`` of the same size and pose sees it: each pixel samples the pinhole image along its ray (bilinear)."""
    import cv2

    h, w = image.shape[:2]
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)  # COLMAP pixel centres
    rays = np.asarray(camera.cam_from_img(np.stack([u.ravel(), v.ravel()], axis=1)), dtype=np.float64)  # z = 1
    f, cx, cy = pinhole
    map_u = (rays[:, 0] * f + cx - 0.5).reshape(h, w).astype(np.float32)  # array indices of the pinhole image
    map_v = (rays[:, 1] * f + cy - 0.5).reshape(h, w).astype(np.float32)
    return cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def perturb_image(image: np.ndarray, top: int, bottom: int, right: int) -> np.ndarray:
    """(H + top + bottom, W − right, C) ``image`` with its first row repeated ``top`` times above, its last row
    ``bottom`` times below, and its last ``right`` columns removed."""
    if top:
        image = np.concatenate([image[:1]] * top + [image], axis=0)
    if bottom:
        image = np.concatenate([image] + [image[-1:]] * bottom, axis=0)
    if right:
        image = image[:, : image.shape[1] - right]
    return np.ascontiguousarray(image)


def _sample_points(cams: list[CamFile], depths: np.ndarray, points_per_view: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, 3) world points of GT pixels drawn per view, (P,) their depth in that view, (P,) that view."""
    world, depth, source = [], [], []
    for v, cam in enumerate(cams):  # a loop over views, each vectorised over its pixels
        rows, cols = np.nonzero(depths[v] > 0)
        if len(rows) < points_per_view:
            raise ValueError(f"view {v} has {len(rows)} GT pixels, fewer than points_per_view={points_per_view}")
        pick = rng.choice(len(rows), size=points_per_view, replace=False)
        z = depths[v][rows[pick], cols[pick]].astype(np.float64)
        ray = np.linalg.inv(cam.intrinsic) @ np.stack([cols[pick], rows[pick], np.ones(points_per_view)])
        e = cam.extrinsic
        world.append((e[:3, :3].T @ (ray * z - e[:3, 3:4])).T)
        depth.append(z)
        source.append(np.full(points_per_view, v))
    return np.concatenate(world), np.concatenate(depth), np.concatenate(source)


def export_colmap(scene: Path, out: Path, *, text: bool = False, points_per_view: int = 2000, seed: int = 0,
                  names: Sequence[str] | None = None, perturb: dict[int, tuple[int, int, int]] | None = None,
                  camera_model: str | None = None, blind_view: int | None = None,
                  point_noise_px: float = 0.0, radial_distortion: float = 0.0) -> ColmapScene:
    """Write the synthetic scene folder ``scene`` as a COLMAP model in ``out/model`` and images in ``out/images``.

    Args:
        scene: a synthetic scene folder (``images/``, ``cams/``, ``depths/``; ``ramvsnet synth``'s scene_XXXX).
        out: folder to create (its ``images`` and ``model`` must not exist).
        text: text model (classic layout: cameras, images, points3D only) instead of binary (with rigs, frames).
        points_per_view: GT pixels drawn per view for the SfM points (before dropping those seen by < 2 views).
        seed: seed of the draw and of the noise.
        names: COLMAP image name per synthetic view (default ``f"{v:08d}.png"``); unique, one per view at least.
        perturb: per synthetic view, (rows added on top, rows added at the bottom, columns removed on the right),
            as COLMAP's undistorter makes sizes differ by a pixel; added rows repeat the edge row. Default: none.
        camera_model: force this COLMAP model for every camera (distortion parameters zero).
        blind_view: a synthetic view left out of every track (it observes no SfM point).
        point_noise_px: σ of the 3D noise on each SfM point, in pixels at its depth in the view it was drawn from.
        radial_distortion: k of ``SIMPLE_RADIAL`` cameras and images rendered through that lens (0: pinhole).

    Returns:
        :class:`ColmapScene` (``cams`` and ``sizes`` are those of the pinhole views the lens was applied to).

    Raises:
        ValueError: too few names, repeated names, a view with fewer GT pixels than ``points_per_view``, or a
            distortion with another ``camera_model`` than ``SIMPLE_RADIAL`` or a view with fx ≠ fy.
    """
    import pycolmap

    scene, out = Path(scene), Path(out)
    views = len(list((scene / "cams").glob("*_cam.txt")))
    names = [f"{v:08d}.png" for v in range(views)] if names is None else list(names)[:views]
    if len(names) < views or len(set(names)) < views:
        raise ValueError(f"names: need {views} distinct names, got {names}")
    perturb = perturb or {}
    if radial_distortion and camera_model not in (None, "SIMPLE_RADIAL"):
        raise ValueError(f"radial_distortion needs SIMPLE_RADIAL cameras, not {camera_model}")
    if radial_distortion:
        camera_model = "SIMPLE_RADIAL"
    cams = [read_cam_file(scene / "cams" / f"{v:08d}_cam.txt") for v in range(views)]
    depths = np.stack([read_pfm(scene / "depths" / f"{v:08d}.pfm") for v in range(views)])
    rng = np.random.default_rng(seed)
    points, depth, source = _sample_points(cams, depths, points_per_view, rng)
    seen = point_visibility(points, depths, np.stack([c.extrinsic for c in cams]),
                            np.stack([c.intrinsic for c in cams]))
    keep = seen.sum(axis=0) >= 2
    points, depth, source, seen = points[keep], depth[keep], source[keep], seen[:, keep]
    if blind_view is not None:
        seen[blind_view] = False
    noisy = points
    if point_noise_px > 0:
        focal = np.array([c.intrinsic[0, 0] for c in cams])[source]
        noisy = points + rng.normal(size=points.shape) * (point_noise_px * depth / focal)[:, None]

    images_dir, model_dir = out / "images", out / "model"
    images_dir.mkdir(parents=True)
    model_dir.mkdir(parents=True)
    rec = pycolmap.Reconstruction()
    image_ids = [100 + 7 * ((views - v) % views) for v in range(views)]
    pad_top, sizes = [], []
    for v, cam in enumerate(cams):  # a loop over views: one camera and image each
        top, bottom, right = perturb.get(v, (0, 0, 0))
        source_image = scene / "images" / f"{v:08d}.png"
        image = read_image(source_image)
        copy_file = ((top, bottom, right) == (0, 0, 0) and not radial_distortion
                     and Path(names[v]).suffix.lower() == ".png")  # the synthetic PNG as it is
        image = perturb_image(image, top, bottom, right)
        pad_top.append(top)
        sizes.append((image.shape[0], image.shape[1]))
        k = cam.intrinsic
        square = bool(np.isclose(k[0, 0], k[1, 1], rtol=1e-9))
        if radial_distortion and not square:
            raise ValueError(f"view {v}: radial_distortion needs fx = fy, got {k[0, 0]} and {k[1, 1]}")
        model = camera_model or ("SIMPLE_PINHOLE" if v % 2 == 0 and square else "PINHOLE")
        camera = pycolmap.Camera.create_from_model_name(v + 1, model, k[0, 0], image.shape[1], image.shape[0])
        camera.principal_point_x, camera.principal_point_y = k[0, 2] + 0.5, k[1, 2] + top + 0.5
        if len(camera.focal_length_idxs()) == 2:
            camera.focal_length_y = k[1, 1]
        e = cam.extrinsic
        cam_points = points @ e[:3, :3].T + e[:3, 3]
        pix = cam_points @ k.T
        uv = pix[:, :2] / pix[:, 2:3] + np.array([0.5, 0.5 + top])
        if radial_distortion:
            pinhole = np.array([k[0, 0], camera.principal_point_x, camera.principal_point_y])
            params = np.asarray(camera.params, dtype=np.float64).copy()
            params[3] = radial_distortion
            camera.params = params
            image = _through_lens(image, camera, pinhole)
            uv = np.asarray(camera.img_from_cam(cam_points, check_cheirality=False), dtype=np.float64)
        if copy_file:
            shutil.copyfile(source_image, images_dir / names[v])
        else:
            write_image(images_dir / names[v], image)
        rec.add_camera_with_trivial_rig(camera)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(e[:3, :3]), e[:3, 3])
        rec.add_image_with_trivial_frame(pycolmap.Image(name=names[v], keypoints=uv[seen[v]], camera_id=v + 1,
                                                        image_id=image_ids[v]), pose)
    index_in_view = np.cumsum(seen, axis=1) - 1
    for p in range(len(points)):  # pycolmap adds one point (with its track) at a time
        track = pycolmap.Track()
        for v in np.nonzero(seen[:, p])[0]:
            track.add_element(image_ids[v], int(index_in_view[v, p]))
        rec.add_point3D(noisy[p], track)
    if text:
        rec.write_text(str(model_dir))
        for extra in ("rigs.txt", "frames.txt"):
            (model_dir / extra).unlink(missing_ok=True)
    else:
        rec.write_binary(str(model_dir))
    order = sorted(range(views), key=lambda v: names[v])
    return ColmapScene(model=model_dir, images=images_dir, cams=cams, depths=depths, pad_top=pad_top, sizes=sizes,
                       names=names, order=order, points=noisy, exact_points=points)
