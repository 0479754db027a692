import shutil
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.io.images import read_image, write_image, write_mask
from ramvsnet.io.pair_file import read_pair_file, write_pair_file
from ramvsnet.io.pfm import write_pfm
from tests.scene_factory import plane_intrinsic, write_plane_scene


def test_plane_scene_loads(plane_scene: Path) -> None:
    scene = load_scene_folder(plane_scene)
    assert scene.name == "plane" and scene.image_size == (64, 80) and scene.view_ids == [0, 1, 2]
    assert scene.has_depths and not scene.has_regions and scene.scene_json_path is not None
    assert scene.depth_range() == pytest.approx((480.0, 720.0))
    view = scene.views[1]
    assert view.load_image().shape == (64, 80, 3) and view.load_textureless() is None
    np.testing.assert_array_equal(view.load_depth(), np.full((64, 80), 600.0, np.float32))
    np.testing.assert_allclose(view.cam.intrinsic, plane_intrinsic(64, 80))


def test_plane_scene_is_photo_consistent(plane_scene: Path) -> None:
    """View 1 pixel u sees what view 0 sees at u + disparity (3 px): the factory renders one surface."""
    scene = load_scene_folder(plane_scene)
    a = scene.views[0].load_image().astype(float)
    b = scene.views[1].load_image().astype(float)
    assert np.abs(b[:, :-3] - a[:, 3:]).max() <= 1.0
    assert np.abs(b - a).mean() > 3.0


def test_regions_and_jpg(tmp_path: Path) -> None:
    root = write_plane_scene(tmp_path / "s", regions=True)
    image = root / "images" / "00000001.png"
    write_image(root / "images" / "00000001.jpg", read_image(image))
    image.unlink()
    scene = load_scene_folder(root)
    assert scene.has_regions and scene.views[1].image_path.suffix == ".jpg"
    assert not scene.views[0].load_boundary().any()


def _expect(root: Path, source: Path, field: str = "") -> InputError:
    with pytest.raises(InputError) as info:
        load_scene_folder(root)
    assert info.value.source == str(source), str(info.value)
    assert info.value.field == field, str(info.value)
    return info.value


def test_missing_parts(tmp_path: Path) -> None:
    root = write_plane_scene(tmp_path / "s")
    _expect(tmp_path / "nope", tmp_path / "nope")
    (root / "pair.txt").unlink()
    _expect(root, root / "pair.txt")
    shutil.rmtree(root / "cams")
    _expect(root, root / "cams")
    shutil.rmtree(root / "images")
    _expect(root, root / "images")


def test_missing_cam_file(plane_scene: Path) -> None:
    (plane_scene / "cams" / "00000002_cam.txt").unlink()
    _expect(plane_scene, plane_scene / "cams" / "00000002_cam.txt")


def test_image_not_in_pair_and_pair_not_in_images(plane_scene: Path) -> None:
    pairs = read_pair_file(plane_scene / "pair.txt")
    write_pair_file(plane_scene / "pair.txt", {v: [(s, w) for s, w in p if s != 2] for v, p in pairs.items()
                                                if v != 2})
    _expect(plane_scene, plane_scene / "pair.txt", "view 2")
    (plane_scene / "images" / "00000002.png").unlink()
    load_scene_folder(plane_scene)
    (plane_scene / "images" / "00000001.png").unlink()
    _expect(plane_scene, plane_scene / "pair.txt", "view 1")


def test_fewer_than_two_views(tmp_path: Path) -> None:
    root = write_plane_scene(tmp_path / "s", num_views=2)
    (root / "images" / "00000001.png").unlink()
    write_pair_file(root / "pair.txt", {0: []})
    _expect(root, root / "pair.txt")


def test_mixed_image_sizes_name_first_odd_file(plane_scene: Path) -> None:
    odd = plane_scene / "images" / "00000001.png"
    write_image(odd, np.zeros((64, 81, 3), np.uint8))
    write_image(plane_scene / "images" / "00000002.png", np.zeros((60, 80, 3), np.uint8))
    error = _expect(plane_scene, odd, "size")
    assert "64×81" in error.message


def test_bad_image_name_and_duplicate_view(plane_scene: Path) -> None:
    write_image(plane_scene / "images" / "00000001.jpg", np.zeros((64, 80, 3), np.uint8))
    _expect(plane_scene, plane_scene / "images" / "00000001.png")
    (plane_scene / "images" / "00000001.jpg").unlink()
    write_image(plane_scene / "images" / "view.png", np.zeros((64, 80, 3), np.uint8))
    _expect(plane_scene, plane_scene / "images" / "view.png")


def test_malformed_cam_and_pair_propagate(plane_scene: Path) -> None:
    cam = plane_scene / "cams" / "00000001_cam.txt"
    text = cam.read_text()
    cam.write_text(text.replace("intrinsic", "intrinsics"))
    _expect(plane_scene, cam, "intrinsic")
    cam.write_text(text)
    (plane_scene / "pair.txt").write_text("3\n0\n1 1 1.0\n")
    _expect(plane_scene, plane_scene / "pair.txt", "line 1")


def test_depth_and_region_of_wrong_size(plane_scene: Path) -> None:
    depth = plane_scene / "depths" / "00000001.pfm"
    write_pfm(depth, np.ones((64, 79), np.float32))
    _expect(plane_scene, depth, "size")
    write_pfm(depth, np.ones((64, 80), np.float32))
    region = plane_scene / "regions" / "00000000_boundary.png"
    write_mask(region, np.zeros((32, 80), bool))
    _expect(plane_scene, region, "size")


def test_invalid_depth_is_zero(plane_scene: Path) -> None:
    depth = np.full((64, 80), 600.0, np.float32)
    depth[0, 0], depth[1, 1], depth[2, 2] = np.nan, np.inf, -3.0
    write_pfm(plane_scene / "depths" / "00000000.pfm", depth)
    out = load_scene_folder(plane_scene).views[0].load_depth()
    assert out[0, 0] == out[1, 1] == out[2, 2] == 0 and (out > 0).sum() == 64 * 80 - 3
