"""``export_colmap``: default names, and ``point_noise_px`` moving the SfM points by the stated pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ramvsnet.importers.colmap_export import export_colmap
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import write_scene

CONFIG = SynthConfig(views=4, height=48, width=64, lightings=1, seed=5)


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scene(tmp_path_factory.mktemp("synth") / "scene", CONFIG)


def test_default_names_and_exact_points(synth: Path, tmp_path: Path) -> None:
    import pycolmap

    colmap = export_colmap(synth, tmp_path / "colmap", points_per_view=200)
    assert colmap.names == [f"{v:08d}.png" for v in range(CONFIG.views)]
    assert colmap.order == list(range(CONFIG.views))
    assert sorted(p.name for p in colmap.images.iterdir()) == colmap.names
    assert (colmap.images / "00000001.png").read_bytes() == (synth / "images" / "00000001.png").read_bytes()
    np.testing.assert_array_equal(colmap.points, colmap.exact_points)
    rec = pycolmap.Reconstruction(str(colmap.model))
    assert sorted(image.name for image in rec.images.values()) == colmap.names
    assert len(rec.points3D) == len(colmap.points)
    k = colmap.cams[0].intrinsic
    camera = rec.cameras[1]
    np.testing.assert_allclose(camera.principal_point_x, k[0, 2] + 0.5)
    np.testing.assert_allclose(camera.principal_point_y, k[1, 2] + 0.5)


def test_point_noise_px(synth: Path, tmp_path: Path) -> None:
    import pycolmap

    exact = export_colmap(synth, tmp_path / "exact", points_per_view=500, seed=1)
    noisy = export_colmap(synth, tmp_path / "noisy", points_per_view=500, seed=1, point_noise_px=2.0)
    np.testing.assert_array_equal(noisy.exact_points, exact.points)  # the same draw and tracks
    offset = noisy.points - noisy.exact_points
    # σ per axis = 2 px at the point's depth; every point's depth in view 0 is its depth there if drawn from it
    k, e = exact.cams[0].intrinsic, exact.cams[0].extrinsic
    z = (exact.points @ e[:3, :3].T + e[:3, 3])[:, 2]
    sigma = 2.0 * z / k[0, 0]
    ratio = np.linalg.norm(offset, axis=1) / sigma  # ~ chi with 3 d.o.f. where view 0 was the source
    assert 1.3 < np.median(ratio) < 1.8  # chi(3) median 1.54
    rec = pycolmap.Reconstruction(str(noisy.model))
    stored = np.array(sorted(tuple(p.xyz) for p in rec.points3D.values()))
    np.testing.assert_allclose(stored, np.array(sorted(map(tuple, noisy.points))), atol=1e-9)
    assert sum(len(image.points2D) for image in rec.images.values()) == sum(
        len(image.points2D) for image in pycolmap.Reconstruction(str(exact.model)).images.values())


def test_radial_distortion(synth: Path, tmp_path: Path) -> None:
    """SIMPLE_RADIAL cameras with k; each keypoint, undistorted by COLMAP's model, is the pinhole projection of its
    3D point; the centre pixel keeps its colour while the border moves (k > 0 pushes it outwards)."""
    import pycolmap

    from ramvsnet.io.images import read_image

    colmap = export_colmap(synth, tmp_path / "colmap", points_per_view=200, radial_distortion=0.2)
    rec = pycolmap.Reconstruction(str(colmap.model))
    for image in rec.images.values():
        camera = rec.cameras[image.camera_id]
        assert camera.model_name == "SIMPLE_RADIAL" and camera.params[3] == pytest.approx(0.2)
        view = colmap.names.index(image.name)
        k, e = colmap.cams[view].intrinsic, colmap.cams[view].extrinsic
        xy = np.array([p.xy for p in image.points2D])
        xyz = np.array([rec.points3D[p.point3D_id].xyz for p in image.points2D])
        rays = np.asarray(camera.cam_from_img(xy))
        cam = xyz @ e[:3, :3].T + e[:3, 3]
        np.testing.assert_allclose(rays, cam[:, :2] / cam[:, 2:], atol=1e-6)
        moved = np.linalg.norm(xy - ((cam @ k.T)[:, :2] / cam[:, 2:] + 0.5), axis=1)
        assert moved.max() > 1.0  # the lens moves the outer keypoints by pixels
        distorted, sharp = read_image(colmap.images / image.name), read_image(synth / "images" / f"{view:08d}.png")
        cy, cx = np.rint(k[1, 2]).astype(int), np.rint(k[0, 2]).astype(int)
        assert np.abs(distorted[cy, cx].astype(int) - sharp[cy, cx].astype(int)).max() <= 8
        assert not np.array_equal(distorted, sharp)
    with pytest.raises(ValueError, match="SIMPLE_RADIAL"):
        export_colmap(synth, tmp_path / "other", radial_distortion=0.2, camera_model="OPENCV")
