"""Predictor.predict refuses user mistakes with an InputError naming the argument, before any network work, and
accepts the input types it documents (uint16 images, numpy integers, lists of same-size views)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import ramvsnet
from ramvsnet.errors import InputError
from ramvsnet.io.cam_file import CamFile, read_cam_file, write_cam_file
from ramvsnet.predictor import Predictor
from tests.scene_factory import plane_intrinsic

HEIGHT, WIDTH, VIEWS = 64, 80, 3
DEPTH_RANGE = (500.0, 700.0)


class _Reached(Exception):
    """Raised by the stubbed forward: the call got past every check; carries the forward's arguments."""

    def __init__(self, imgs: torch.Tensor, factor: int, planes: tuple[int, int, int] | None, theta: float) -> None:
        super().__init__("forward reached")
        self.imgs, self.factor, self.planes, self.theta = imgs, factor, planes, theta


def _stub_forward(self, imgs, k, e, depth_range, factor, planes, theta):
    raise _Reached(imgs, factor, planes, theta)


@pytest.fixture(scope="module")
def predictor() -> Predictor:
    return ramvsnet.load("ramvsnet", device="cpu")


@pytest.fixture(scope="module")
def casmvsnet() -> Predictor:
    return ramvsnet.load("casmvsnet", device="cpu")


@pytest.fixture
def stubbed(monkeypatch) -> None:
    """Predictor._forward raises _Reached: a refusal must come before it, an accepted call reaches it."""
    monkeypatch.setattr(Predictor, "_forward", _stub_forward)


def _inputs(views: int = VIEWS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(V, H, W, 3) uint8 random images, (V, 3, 3) K and (V, 4, 4) world→camera of cameras along x."""
    images = np.random.default_rng(0).integers(0, 256, (views, HEIGHT, WIDTH, 3), dtype=np.uint8)
    intrinsics = np.stack([plane_intrinsic(HEIGHT, WIDTH)] * views)
    extrinsics = np.stack([np.eye(4)] * views)
    extrinsics[:, 0, 3] = -10.0 * np.arange(views)
    return images, intrinsics, extrinsics


def _reached(predictor: Predictor, *args, **kwargs) -> _Reached:
    with pytest.raises(_Reached) as info:
        predictor.predict(*args, **kwargs)
    return info.value


# 1. image dtypes and value ranges


@pytest.mark.parametrize("make, match", [
    (lambda im: im.astype(np.float32), "divide 0..255 images by 255"),
    (lambda im: im.astype(np.float64), "divide 0..255 images by 255"),
    (lambda im: torch.from_numpy(im).float(), "divide 0..255 images by 255"),
    (lambda im: im.astype(np.int64), "uint8, uint16 or floating point.*int64"),
    (lambda im: im.astype(np.int32), "uint8, uint16 or floating point.*int32"),
    (lambda im: im > 127, "uint8, uint16 or floating point.*bool"),
    (lambda im: im / 255.0 - 0.5, "must not be negative"),
])
def test_images_of_the_wrong_dtype_or_range_are_refused(predictor, stubbed, make, match):
    images, k, e = _inputs()
    with pytest.raises(InputError, match=match) as info:
        predictor.predict(make(images), k, e, DEPTH_RANGE)
    assert (info.value.source, info.value.field) == ("Predictor.predict", "images")


def test_uint16_images_scale_by_65535_as_uint8_ones_by_255(predictor, stubbed):
    images, k, e = _inputs()
    as_uint8 = _reached(predictor, images, k, e, DEPTH_RANGE).imgs
    as_uint16 = _reached(predictor, images.astype(np.uint16) * 257, k, e, DEPTH_RANGE).imgs
    as_float = _reached(predictor, images / 255.0, k, e, DEPTH_RANGE).imgs
    torch.testing.assert_close(as_uint16, as_uint8)
    torch.testing.assert_close(as_float, as_uint8)
    assert float(as_uint16.max()) <= 1.0


# 2. cameras: the cam-file reader's checks, per view


def _zero_focal(k, e):
    k[1, 0, 0] = 0.0


def _transposed_k(k, e):
    k[1] = k[1].T.copy()


def _negative_fx(k, e):
    k[1, 0, 0] *= -1.0


def _negative_fy(k, e):
    k[1, 1, 1] *= -1.0


def _scaled_rotation(k, e):
    e[1, :3, :3] *= 2.0


def _reflection(k, e):
    e[1, 0, :3] *= -1.0


def _zero_last_row(k, e):
    e[1, 3] = 0.0


@pytest.mark.parametrize("spoil, field, match", [
    (_zero_focal, "intrinsics", "singular"),
    (_transposed_k, "intrinsics", "last row must be '0 0 1'"),
    (_negative_fx, "intrinsics", "focal lengths must be > 0"),
    (_negative_fy, "intrinsics", "focal lengths must be > 0"),
    (_scaled_rotation, "extrinsics", "not a rotation"),
    (_reflection, "extrinsics", "not a rotation"),
    (_zero_last_row, "extrinsics", "last row must be '0 0 0 1'"),
])
def test_cameras_are_checked_per_view_as_cam_files_are(predictor, stubbed, tmp_path, spoil, field, match):
    images, k, e = _inputs()
    spoil(k, e)
    with pytest.raises(InputError, match=match) as info:
        predictor.predict(images, k, e, DEPTH_RANGE)
    assert (info.value.source, info.value.field) == ("Predictor.predict", field)
    assert info.value.message.startswith("view 1: ")
    path = tmp_path / "00000001_cam.txt"  # the same camera in a cam file: the reader's own words
    write_cam_file(path, CamFile(e[1], k[1], DEPTH_RANGE[0], 1.0, 192, DEPTH_RANGE[1]))
    with pytest.raises(InputError) as read:
        read_cam_file(path)
    assert info.value.message == f"view 1: {read.value.message}"


def test_valid_float32_and_torch_cameras_pass(predictor, stubbed):
    images, k, e = _inputs()
    _reached(predictor, images, k.astype(np.float32), e.astype(np.float32), DEPTH_RANGE)
    _reached(predictor, images, torch.from_numpy(k), torch.from_numpy(e), DEPTH_RANGE)


# 3. the number of views


def test_a_single_view_is_refused(predictor, stubbed):
    images, k, e = _inputs()
    with pytest.raises(InputError, match="V ≥ 2") as info:
        predictor.predict(images[:1], k[:1], e[:1], DEPTH_RANGE)
    assert (info.value.source, info.value.field) == ("Predictor.predict", "images")


# 4. θ for a network without θ-fusion


def test_casmvsnet_refuses_theta(casmvsnet, stubbed):
    images, k, e = _inputs()
    with pytest.raises(InputError, match=r"does not apply: .*casmvsnet weights \(no distance branch, no θ-fusion\)"
                       ) as info:
        casmvsnet.predict(images, k, e, DEPTH_RANGE, theta=0.5)
    assert (info.value.source, info.value.field) == ("Predictor.predict", "theta")


def test_casmvsnet_reports_no_theta(casmvsnet):
    images, k, e = _inputs(2)
    pred = casmvsnet.predict(images, k, e, DEPTH_RANGE, planes=(8, 4, 2), precision="fp32")
    assert pred.theta is None and pred.kept_mass is None and pred.planes == (8, 4, 2)


# 5. planes and theta


@pytest.mark.parametrize("planes", [48, (48.7, 32.2, 8.9), (True, 32, 8), (64, 32), (300, 32, 8), (1, 32, 8),
                                    (-8, 4, 2), "64,32", "64,32,x", [64, 32, None]])
def test_bad_planes_are_refused(predictor, stubbed, planes):
    images, k, e = _inputs()
    with pytest.raises(InputError) as info:
        predictor.predict(images, k, e, DEPTH_RANGE, planes=planes)
    assert (info.value.source, info.value.field) == ("Predictor.predict", "planes")


@pytest.mark.parametrize("planes", ["8,4,2", (8, 4, 2), [8, 4, 2], np.array([8, 4, 2]),
                                    (np.int64(8), np.int32(4), 2), torch.tensor([8, 4, 2])])
def test_integer_planes_of_any_kind_are_accepted(predictor, stubbed, planes):
    images, k, e = _inputs()
    assert _reached(predictor, images, k, e, DEPTH_RANGE, planes=planes).planes == (8, 4, 2)


@pytest.mark.parametrize("theta", ["abc", "0.5", 0, 0.0, -0.1, 1.5, float("nan"), float("inf"), True, None])
def test_bad_theta_is_refused(predictor, stubbed, theta):
    images, k, e = _inputs()
    if theta is None:
        assert _reached(predictor, images, k, e, DEPTH_RANGE, theta=theta).theta == predictor.config.theta
        return
    with pytest.raises(InputError, match="must be a number in \\(0, 1\\]") as info:
        predictor.predict(images, k, e, DEPTH_RANGE, theta=theta)
    assert (info.value.source, info.value.field) == ("Predictor.predict", "theta")


@pytest.mark.parametrize("theta", [0.5, 1, np.float32(0.25), np.float64(1.0)])
def test_numeric_theta_is_accepted(predictor, stubbed, theta):
    images, k, e = _inputs()
    reached = _reached(predictor, images, k, e, DEPTH_RANGE, theta=theta)
    assert reached.theta == float(theta) and isinstance(reached.theta, float)


# 6. lists of views, integer types for upscale


def test_views_of_different_sizes_say_so(predictor, stubbed):
    images, k, e = _inputs(2)
    with pytest.raises(InputError, match="the views must share one size") as info:
        predictor.predict([images[0], images[1, :50]], k, e, DEPTH_RANGE)
    assert (info.value.source, info.value.field) == ("Predictor.predict", "images")
    with pytest.raises(InputError, match="the views must share one size"):
        predictor.predict([torch.from_numpy(images[0]), torch.from_numpy(images[1, :, :70])], k, e, DEPTH_RANGE)


def test_a_list_of_same_size_views_is_stacked(predictor, stubbed):
    images, k, e = _inputs()
    stacked = _reached(predictor, images, k, e, DEPTH_RANGE).imgs
    torch.testing.assert_close(_reached(predictor, list(images), k, e, DEPTH_RANGE).imgs, stacked)
    torch.testing.assert_close(_reached(predictor, [torch.from_numpy(i) for i in images], k, e, DEPTH_RANGE).imgs,
                               stacked)


@pytest.mark.parametrize("upscale", [2, np.int64(2), np.int32(2), np.uint8(2)])
def test_upscale_accepts_any_integer_type(predictor, stubbed, upscale):
    images, k, e = _inputs()
    reached = _reached(predictor, images, k, e, DEPTH_RANGE, upscale=upscale)
    assert reached.factor == 2 and type(reached.factor) is int


@pytest.mark.parametrize("upscale", [True, np.bool_(True), 2.0, np.float64(2.0), np.int64(5), "2"])
def test_upscale_refuses_non_integers(predictor, stubbed, upscale):
    images, k, e = _inputs()
    with pytest.raises(InputError) as info:
        predictor.predict(images, k, e, DEPTH_RANGE, upscale=upscale)
    assert (info.value.source, info.value.field) == ("Predictor.predict", "upscale")


def test_load_names_what_it_was_given(tmp_path):
    """A folder is not a weights file, and a mistyped model name lists the bundled ones."""
    with pytest.raises(InputError, match="is a folder, not a weights file"):
        ramvsnet.load(tmp_path, device="cpu")
    with pytest.raises(InputError, match="not a bundled model .*ramvsnet") as info:
        ramvsnet.load("RAMVSNet", device="cpu")
    assert info.value.source == "RAMVSNet"
    with pytest.raises(InputError, match="weights file does not exist"):
        ramvsnet.load(tmp_path / "missing.safetensors", device="cpu")
