import numpy as np
import pytest

from ramvsnet.data.transforms import (
    ViewArrays,
    center_crop_origin,
    crop_view,
    enlarge_view,
    fit_to_multiple,
    random_crop_origin,
    resize_cover,
    resize_view,
)

K = np.array([[70.0, 0.0, 41.3], [0.0, 66.0, 30.8], [0.0, 0.0, 1.0]])
POINT = np.array([0.9, -0.35, 4.0])  # camera frame; projects near (57.05, 25.03)


def _project(intrinsic: np.ndarray, point: np.ndarray = POINT) -> np.ndarray:
    pix = intrinsic @ point
    return pix[:2] / pix[2]


def _blob_view(height: int = 64, width: int = 80, sigma: float = 2.5) -> ViewArrays:
    """A float image whose only feature is a Gaussian blob centred exactly on POINT's projection."""
    u0, v0 = _project(K)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    blob = np.exp(-((u - u0) ** 2 + (v - v0) ** 2) / (2 * sigma ** 2)).astype(np.float32)
    return ViewArrays(image=np.repeat(blob[..., None], 3, axis=2), intrinsic=K.copy())


def _centroid(image: np.ndarray) -> np.ndarray:
    weight = image[..., 0].astype(np.float64)
    v, u = np.mgrid[0:weight.shape[0], 0:weight.shape[1]]
    return np.array([(weight * u).sum(), (weight * v).sum()]) / weight.sum()


@pytest.mark.parametrize(("height", "width"), [(40, 56), (32, 48), (96, 112), (128, 160)])
def test_resize_keeps_projection_on_the_image_content(height: int, width: int) -> None:
    view = _blob_view()
    out = resize_view(view, height, width)
    assert out.image.shape == (height, width, 3)
    np.testing.assert_allclose(_centroid(out.image), _project(out.intrinsic), atol=0.03)
    assert not np.allclose(out.intrinsic, view.intrinsic)


@pytest.mark.parametrize("factor", [2, 3, 4])
def test_enlarge_keeps_projection_on_the_image_content_and_the_views_pixels(factor: int) -> None:
    """Pixel factor·j of the enlarged view is pixel j of the view (the stride convention), and the blob stays
    where the enlarged intrinsics project its point."""
    view = _blob_view()
    out = enlarge_view(view, factor)
    assert out.image.shape == (64 * factor, 80 * factor, 3)
    np.testing.assert_allclose(out.image[::factor, ::factor], view.image, atol=1e-6)
    np.testing.assert_allclose(_project(out.intrinsic), factor * _project(K), atol=1e-9)
    np.testing.assert_allclose(_centroid(out.image), _project(out.intrinsic), atol=0.03 * factor)
    assert enlarge_view(view, 1) is view


def test_enlarge_keeps_uint8_and_refuses_gt() -> None:
    image = np.random.default_rng(0).integers(0, 256, (6, 7, 3), dtype=np.uint8)
    out = enlarge_view(ViewArrays(image=image, intrinsic=K.copy()), 2)
    assert out.image.dtype == np.uint8 and np.array_equal(out.image[::2, ::2], image)
    with pytest.raises(ValueError):
        enlarge_view(ViewArrays(image=image, intrinsic=K.copy(), depth=np.ones((6, 7), np.float32)), 2)
    with pytest.raises(ValueError):
        enlarge_view(ViewArrays(image=image, intrinsic=K.copy()), 0)


def test_crop_then_resize_chain_matches() -> None:
    view = _blob_view()
    out = crop_view(resize_view(view, 48, 60), 5, 17, 32, 40)
    assert out.image.shape == (32, 40, 3)
    np.testing.assert_allclose(_centroid(out.image), _project(out.intrinsic), atol=0.03)
    cropped = crop_view(view, 3, 20, 48, 56)
    np.testing.assert_allclose(_project(cropped.intrinsic), _project(K) - [20, 3], atol=1e-12)
    np.testing.assert_allclose(_centroid(cropped.image), _project(cropped.intrinsic), atol=0.01)


@pytest.mark.parametrize(("height", "width"), [(32, 40), (45, 56), (96, 128)])
def test_depth_and_masks_use_nearest_on_the_same_grid(height: int, width: int) -> None:
    """Each resized depth pixel holds the source pixel nearest to where the intrinsics say it sits."""
    v, u = np.mgrid[0:64, 0:80]
    code = (u + 1000 * v + 1).astype(np.float32)  # source pixel encoded in the depth value
    mask = (u + v) % 2 == 0
    view = ViewArrays(image=np.zeros((64, 80, 3), np.uint8), intrinsic=K.copy(), depth=code, textureless=mask,
                      boundary=~mask)
    out = resize_view(view, height, width)
    assert out.depth.dtype == np.float32 and out.textureless.dtype == bool
    src_u, src_v = (out.depth.astype(np.int64) - 1) % 1000, (out.depth.astype(np.int64) - 1) // 1000
    sx, sy = width / 80, height / 64
    vv, uu = np.mgrid[0:height, 0:width]
    assert np.abs(src_u - ((uu + 0.5) / sx - 0.5)).max() <= 0.5 + 1e-6
    assert np.abs(src_v - ((vv + 0.5) / sy - 0.5)).max() <= 0.5 + 1e-6
    np.testing.assert_array_equal(out.textureless, mask[src_v, src_u])
    np.testing.assert_array_equal(out.boundary, ~out.textureless)
    # the mapping the intrinsics encode: source pixel centre → resized pixel coordinate
    k2 = out.intrinsic
    np.testing.assert_allclose(k2[0, 2], sx * (K[0, 2] + 0.5) - 0.5)
    np.testing.assert_allclose(k2[1, 1], sy * K[1, 1])


def test_crop_rejects_windows_outside() -> None:
    with pytest.raises(ValueError):
        crop_view(_blob_view(), 40, 0, 32, 32)


def test_size_helpers_known_answers() -> None:
    assert resize_cover((1200, 1600), (512, 640)) == (512, 683)
    assert resize_cover((512, 640), (512, 640)) == (512, 640)
    assert resize_cover((64, 80), (96, 96)) == (96, 120)
    assert fit_to_multiple((64, 80)) == (64, 96)
    assert fit_to_multiple((1200, 1600), max_size=800) == (608, 800)
    assert fit_to_multiple((20, 10)) == (32, 32)
    assert fit_to_multiple((64, 80), max_size=4000) == (64, 96)  # never enlarges before snapping
    assert center_crop_origin((600, 800), (512, 640)) == (44, 80)
    rng = np.random.default_rng(0)
    origins = {random_crop_origin(rng, (40, 50), (32, 32)) for _ in range(200)}
    assert all(0 <= t <= 8 and 0 <= l <= 18 for t, l in origins) and len(origins) > 20
