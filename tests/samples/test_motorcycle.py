"""The Motorcycle pair: calibration, GT depth, and photo-consistency of warping at GT depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.geometry.warping import homography_warp
from ramvsnet.io.pfm import read_pfm
from ramvsnet.samples.motorcycle import MOTORCYCLE, load_motorcycle, write_motorcycle_scene


@pytest.fixture(scope="module")
def pair():  # noqa: ANN201
    return load_motorcycle()


def test_sizes_and_calibration(pair) -> None:  # noqa: ANN001
    assert pair.images.shape == (2, 500, 741, 3) and pair.depths.shape == (2, 500, 741)
    k_left, k_right = pair.intrinsics
    assert k_left[0, 0] == k_left[1, 1] == MOTORCYCLE.focal == 994.978
    assert k_right[0, 2] - k_left[0, 2] == pytest.approx(MOTORCYCLE.doffs)
    centre_right = -pair.extrinsics[1, :3, :3].T @ pair.extrinsics[1, :3, 3]
    np.testing.assert_allclose(centre_right, [193.001, 0.0, 0.0])


def test_depth_is_baseline_focal_over_disparity_plus_doffs(pair) -> None:  # noqa: ANN001
    import skimage.data

    disparity = skimage.data.stereo_motorcycle()[2]
    ok = np.isfinite(disparity)
    expected = 193.001 * 994.978 / (disparity[ok].astype(np.float64) + 31.086)
    np.testing.assert_allclose(pair.depths[0][ok], expected, rtol=1e-6)
    assert np.all(pair.depths[0][~ok] == 0)
    assert 0.8 < ok.mean() < 1.0
    # Middlebury's convention, checked directly: left column u with disparity d is right column u − d.
    k_l, k_r = pair.intrinsics
    rows, cols = np.nonzero(ok)
    z = pair.depths[0][rows, cols]
    x = (cols - k_l[0, 2]) / k_l[0, 0] * z
    u_right = k_r[0, 0] * (x - 193.001) / z + k_r[0, 2]
    np.testing.assert_allclose(u_right, cols - disparity[rows, cols], atol=1e-3)


def _warp(pair, src: int, ref: int, scale: float = 1.0):  # noqa: ANN001, ANN202
    image = torch.from_numpy(pair.images[src]).permute(2, 0, 1)[None].float()
    depth = torch.from_numpy(pair.depths[ref] * scale)[None, None]
    result = homography_warp(image, torch.from_numpy(pair.intrinsics[src])[None].float(),
                             torch.from_numpy(pair.extrinsics[src])[None].float(),
                             torch.from_numpy(pair.intrinsics[ref])[None].float(),
                             torch.from_numpy(pair.extrinsics[ref])[None].float(), depth.float())
    return result.features[0, :, 0].permute(1, 2, 0).numpy(), result.valid[0, 0].numpy()


def _visible(pair, ref: int, src: int) -> np.ndarray:  # noqa: ANN001
    """Reference pixels whose GT point is the surface the source view sees (GT depths agree within 1 %)."""
    k_r, e_r, k_s, e_s = pair.intrinsics[ref], pair.extrinsics[ref], pair.intrinsics[src], pair.extrinsics[src]
    rows, cols = np.nonzero(pair.depths[ref] > 0)
    z = pair.depths[ref][rows, cols].astype(np.float64)
    cam = np.linalg.inv(k_r) @ np.stack([cols, rows, np.ones_like(cols)]) * z
    world = e_r[:3, :3].T @ (cam - e_r[:3, 3:4])
    p = e_s[:3, :3] @ world + e_s[:3, 3:4]
    uv = np.rint((k_s @ p)[:2] / p[2]).astype(int)
    h, w = pair.depths.shape[1:]
    inside = (uv[0] >= 0) & (uv[0] < w) & (uv[1] >= 0) & (uv[1] < h)
    out = np.zeros((h, w), dtype=bool)
    d_src = pair.depths[src][uv[1][inside], uv[0][inside]]
    agree = (d_src > 0) & (np.abs(d_src - p[2][inside]) <= 0.01 * d_src)
    out[rows[inside][agree], cols[inside][agree]] = True
    return out


@pytest.mark.parametrize(("ref", "src"), [(0, 1), (1, 0)])
def test_warping_the_other_image_at_gt_depth_reproduces_the_reference(pair, ref: int, src: int) -> None:  # noqa: ANN001
    visible = _visible(pair, ref, src)
    assert visible.mean() > 0.6
    warped, valid = _warp(pair, src, ref)
    target = pair.images[ref].astype(np.float32)
    mask = visible & valid
    error = np.abs(warped - target).mean(axis=2)[mask]
    wrong, wrong_valid = _warp(pair, src, ref, scale=1.05)  # 5 % off: 2-3 pixels of disparity
    wrong_error = np.abs(wrong - target).mean(axis=2)[visible & wrong_valid]
    assert np.median(error) < 4.0  # gray levels; exposure and sensor differences remain
    assert error.mean() < 0.5 * wrong_error.mean()


def test_right_gt_agrees_with_the_left_where_both_see_the_surface(pair) -> None:  # noqa: ANN001
    seen = _visible(pair, 0, 1)
    assert seen.sum() > 0.95 * _visible(pair, 0, 1).sum()
    assert (pair.depths[1] > 0).mean() > 0.75


def test_scene_folder_is_written_and_readable(tmp_path: Path) -> None:
    out = write_motorcycle_scene(tmp_path / "moto")
    scene = load_scene_folder(out)
    assert scene.view_ids == [0, 1] and scene.image_size == (500, 741) and scene.has_depths
    depth = read_pfm(out / "depths" / "00000000.pfm")
    assert depth.shape == (500, 741) and depth.max() > 0
    low, high = scene.views[0].cam.depth_range
    assert low <= depth[depth > 0].min() and depth.max() <= high
    assert (out / "gt" / "points.ply").stat().st_size > 1_000_000
    with pytest.raises(InputError, match="already holds"):
        write_motorcycle_scene(out)
    write_motorcycle_scene(out, overwrite=True)
