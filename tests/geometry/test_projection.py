"""Tests for ramvsnet.geometry.projection against brute-force numpy references and cv2 known answers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from ramvsnet.geometry.projection import (
    OUTSIDE_UV,
    backproject,
    camera_to_world,
    crop_intrinsics,
    depth_to_world,
    invert_rigid,
    pixel_grid,
    project,
    relative_transform,
    scale_intrinsics_for_resize,
    scale_intrinsics_for_stride,
    transform_points,
    world_to_camera,
)
from tests.geometry.cameras import intrinsics, random_extrinsics, random_intrinsics

DTYPES = [torch.float32, torch.float64]


def _tol(dtype: torch.dtype) -> dict[str, float]:
    return {"atol": 1e-4, "rtol": 1e-4} if dtype == torch.float32 else {"atol": 1e-9, "rtol": 1e-9}


def test_pixel_grid_is_row_major_columns_then_rows() -> None:
    grid = pixel_grid(2, 3, dtype=torch.float64)
    expected = torch.tensor([[0, 1, 2, 0, 1, 2], [0, 0, 0, 1, 1, 1], [1, 1, 1, 1, 1, 1]], dtype=torch.float64)
    assert grid.shape == (3, 6)
    assert torch.equal(grid, expected)


@pytest.mark.parametrize("dtype", DTYPES)
def test_backproject_matches_per_pixel_numpy(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(0)
    b, h, w = 2, 4, 5
    ks = np.stack([random_intrinsics(rng, w, h) for _ in range(b)])
    ks[1, 0, 1] = 0.7  # skew must be honoured too
    depth = rng.uniform(1.0, 5.0, (b, h, w))
    pts = backproject(torch.tensor(depth, dtype=dtype), torch.tensor(ks, dtype=dtype))
    assert pts.shape == (b, 3, h, w) and pts.dtype == dtype
    for i in range(b):
        for v in range(h):
            for u in range(w):
                ref = np.linalg.solve(ks[i], [u, v, 1.0]) * depth[i, v, u]
                np.testing.assert_allclose(pts[i, :, v, u].numpy(), ref, **_tol(dtype))


@pytest.mark.parametrize("dtype", DTYPES)
def test_backproject_then_project_round_trips(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(1)
    b, h, w = 3, 6, 9  # non-square
    k = torch.tensor(np.stack([random_intrinsics(rng, w, h) for _ in range(b)]), dtype=dtype)
    depth = torch.tensor(rng.uniform(0.5, 10.0, (b, h, w)), dtype=dtype)
    uv, z = project(backproject(depth, k).reshape(b, 3, -1), k)
    grid = pixel_grid(h, w, dtype=dtype)[:2].expand(b, -1, -1)
    torch.testing.assert_close(uv, grid, **_tol(dtype))
    torch.testing.assert_close(z, depth.reshape(b, -1), **_tol(dtype))


@pytest.mark.parametrize("dtype", DTYPES)
def test_depth_to_world_matches_per_pixel_numpy(dtype: torch.dtype) -> None:
    """The one back-projection of depth maps: Rᵀ (d · K⁻¹ [u, v, 1]ᵀ − t) at [b, v, u], in depth's dtype."""
    rng = np.random.default_rng(5)
    b, h, w = 2, 4, 6
    ks = np.stack([random_intrinsics(rng, w, h) for _ in range(b)])
    ks[0, 0, 1] = 0.4  # skew
    es = np.stack([random_extrinsics(rng) for _ in range(b)])
    depth = rng.uniform(1.0, 5.0, (b, h, w))
    depth[1, 2, 3] = 0.0  # no depth: the camera centre
    # float64 camera matrices with float32 depth: the result follows the depth's dtype
    pts = depth_to_world(torch.tensor(depth, dtype=dtype), torch.tensor(ks), torch.tensor(es))
    assert pts.shape == (b, h, w, 3) and pts.dtype == dtype
    for i in range(b):
        rot, trans = es[i, :3, :3], es[i, :3, 3]
        for v in range(h):
            for u in range(w):
                ref = rot.T @ (np.linalg.solve(ks[i], [u, v, 1.0]) * depth[i, v, u] - trans)
                np.testing.assert_allclose(pts[i, v, u].numpy(), ref, **_tol(dtype))
    np.testing.assert_allclose(pts[1, 2, 3].numpy(), -es[1, :3, :3].T @ es[1, :3, 3], **_tol(dtype))
    # row-major masking gives the points of the pixels with depth in pixel order
    mask = torch.tensor(depth > 0)
    assert torch.equal(pts[mask], pts.reshape(b, h * w, 3)[mask.reshape(b, -1)])


@pytest.mark.parametrize("dtype", DTYPES)
def test_depth_to_world_then_world_to_camera_and_project_round_trips(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(6)
    b, h, w = 3, 5, 7
    k = torch.tensor(np.stack([random_intrinsics(rng, w, h) for _ in range(b)]), dtype=dtype)
    e = torch.tensor(np.stack([random_extrinsics(rng) for _ in range(b)]), dtype=dtype)
    depth = torch.tensor(rng.uniform(0.5, 10.0, (b, h, w)), dtype=dtype)
    world = depth_to_world(depth, k, e).reshape(b, h * w, 3).transpose(1, 2)
    uv, z = project(world_to_camera(world, e), k)
    torch.testing.assert_close(uv, pixel_grid(h, w, dtype=dtype)[:2].expand(b, -1, -1), **_tol(dtype))
    torch.testing.assert_close(z, depth.reshape(b, -1), **_tol(dtype))


def test_depth_to_world_checks_shapes() -> None:
    k, e = torch.eye(3)[None], torch.eye(4)[None]
    with pytest.raises(ValueError, match=r"depth must be \(B, H, W\)"):
        depth_to_world(torch.ones(2, 3), k, e)
    with pytest.raises(ValueError, match="intrinsics must be"):
        depth_to_world(torch.ones(2, 2, 3), k, e)


@pytest.mark.parametrize("dtype", DTYPES)
def test_world_to_pixels_matches_per_point_numpy(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(2)
    b, n = 3, 7
    ks = np.stack([random_intrinsics(rng, 64, 48) for _ in range(b)])
    es = np.stack([random_extrinsics(rng) for _ in range(b)])
    world = rng.uniform(-1, 1, (b, 3, n)) + np.array([0, 0, 6.0])[None, :, None]
    cam = world_to_camera(torch.tensor(world, dtype=dtype), torch.tensor(es, dtype=dtype))
    cam2 = transform_points(torch.tensor(es, dtype=dtype), torch.tensor(world, dtype=dtype))
    uv, z = project(cam, torch.tensor(ks, dtype=dtype))
    torch.testing.assert_close(cam, cam2)
    for i in range(b):
        for j in range(n):
            p = es[i, :3, :3] @ world[i, :, j] + es[i, :3, 3]
            q = ks[i] @ p
            np.testing.assert_allclose(uv[i, :, j].numpy(), q[:2] / q[2], **_tol(dtype))
            np.testing.assert_allclose(z[i, j].item(), p[2], **_tol(dtype))
    back = camera_to_world(cam, torch.tensor(es, dtype=dtype))
    torch.testing.assert_close(back, torch.tensor(world, dtype=dtype), **_tol(dtype))


def test_invert_rigid_matches_general_inverse() -> None:
    rng = np.random.default_rng(3)
    e = torch.tensor(np.stack([random_extrinsics(rng, 3.0, 5.0) for _ in range(4)]))
    torch.testing.assert_close(invert_rigid(e), torch.linalg.inv(e))
    torch.testing.assert_close(invert_rigid(e) @ e, torch.eye(4, dtype=e.dtype).expand(4, 4, 4))


def test_relative_transform_maps_reference_camera_points_to_source_camera() -> None:
    rng = np.random.default_rng(4)
    ref = torch.tensor(np.stack([random_extrinsics(rng) for _ in range(2)]))
    src = torch.tensor(np.stack([random_extrinsics(rng) for _ in range(2)]))
    world = torch.tensor(rng.normal(size=(2, 3, 5)))
    via_world = world_to_camera(world, src)
    direct = transform_points(relative_transform(ref, src), world_to_camera(world, ref))
    torch.testing.assert_close(direct, via_world)


@pytest.mark.parametrize("dtype", DTYPES)
def test_project_behind_camera_is_finite_sentinel_with_finite_gradient(dtype: torch.dtype) -> None:
    k = torch.tensor(intrinsics(10, 10, 4, 3), dtype=dtype)[None]
    pts = torch.tensor([[[1.0, 1.0, 1.0, 0.2], [0.5, 0.5, 0.5, 0.1], [2.0, 0.0, -3.0, 1e-7]]], dtype=dtype)
    pts.requires_grad_(True)
    uv, z = project(pts, k)
    assert torch.isfinite(uv).all()
    assert torch.all(uv[0, :, 1:] == OUTSIDE_UV)  # z = 0, z < 0, 0 < z ≤ eps
    torch.testing.assert_close(uv[0, :, 0], torch.tensor([10 * 0.5 + 4, 10 * 0.25 + 3], dtype=dtype))
    torch.testing.assert_close(z, pts[:, 2])
    uv.sum().backward()
    assert torch.isfinite(pts.grad).all()
    assert torch.all(pts.grad[0, :, 1:] == 0)


def _resized_ramp_lookup(width: int, new_width: int, query_u: np.ndarray) -> np.ndarray:
    """Original column coordinate that cv2.resize (bilinear) puts at (fractional) new column ``query_u``."""
    ramp = np.tile(np.arange(width, dtype=np.float32), (3, 1))
    resized = cv2.resize(ramp, (new_width, 3), interpolation=cv2.INTER_LINEAR)[1]
    return np.interp(query_u, np.arange(new_width), resized)


@pytest.mark.parametrize("new_width", [20, 30, 80, 100])
def test_scale_intrinsics_for_resize_agrees_with_cv2_resize(new_width: int) -> None:
    width = 40
    k = intrinsics(50.0, 50.0, 19.3, 15.0)
    sx = new_width / width
    k2 = scale_intrinsics_for_resize(k, sx, sx)
    pts = np.stack([np.linspace(-0.2, 0.2, 9), np.zeros(9), np.full(9, 1.0)])  # stays inside the image
    u_old = (k @ pts)[0] / pts[2]
    u_new = (k2 @ pts)[0] / pts[2]
    # The resized image at the new pixel must hold what the original held at the old pixel.
    np.testing.assert_allclose(_resized_ramp_lookup(width, new_width, u_new), u_old, atol=2e-3)
    np.testing.assert_allclose(k2[0, 0], 50.0 * sx)


def test_intrinsics_helpers_work_on_torch_and_numpy_and_do_not_modify_input() -> None:
    k_np = intrinsics(100.0, 110.0, 32.0, 24.0)
    k_t = torch.tensor(k_np, dtype=torch.float32)[None].expand(2, 3, 3)
    before = k_np.copy()
    stride = scale_intrinsics_for_stride(k_np, 4)
    np.testing.assert_allclose(stride, intrinsics(25.0, 27.5, 8.0, 6.0))
    torch.testing.assert_close(scale_intrinsics_for_stride(k_t, 4), torch.tensor(stride, dtype=torch.float32)
                               .expand(2, 3, 3))
    resize = scale_intrinsics_for_resize(k_np, 0.5, 0.25)
    np.testing.assert_allclose(resize, intrinsics(50.0, 27.5, 0.5 * 32.5 - 0.5, 0.25 * 24.5 - 0.5))
    torch.testing.assert_close(scale_intrinsics_for_resize(k_t, 0.5, 0.25)[1],
                               torch.tensor(resize, dtype=torch.float32))
    crop = crop_intrinsics(k_np, 5, 7)
    np.testing.assert_allclose(crop, intrinsics(100.0, 110.0, 27.0, 17.0))
    torch.testing.assert_close(crop_intrinsics(k_t, 5, 7)[0], torch.tensor(crop, dtype=torch.float32))
    np.testing.assert_array_equal(k_np, before)
    assert isinstance(crop_intrinsics(np.eye(3, dtype=np.int64), 1, 1), np.ndarray)
    assert crop_intrinsics(np.eye(3, dtype=np.int64), 1, 1)[0, 2] == -1


def test_stride_intrinsics_put_feature_pixel_j_at_input_pixel_stride_times_j() -> None:
    rng = np.random.default_rng(5)
    k = random_intrinsics(rng, 64, 48)
    pts = rng.uniform(-0.3, 0.3, (3, 10)) + np.array([[0], [0], [2.0]])
    for s in (2, 4):
        uv_in = (k @ pts)[:2] / pts[2]
        ks = scale_intrinsics_for_stride(k, s)
        uv_feat = (ks @ pts)[:2] / pts[2]
        np.testing.assert_allclose(uv_feat * s, uv_in)


def test_crop_intrinsics_agrees_with_array_crop() -> None:
    k = intrinsics(30.0, 30.0, 20.0, 15.0)
    p = np.array([0.11, -0.04, 1.0])
    u, v = (k @ p)[:2] / p[2]
    kc = crop_intrinsics(k, 4, 3)
    uc, vc = (kc @ p)[:2] / p[2]
    img = np.arange(40 * 30).reshape(30, 40)
    assert img[3:, 4:][round(vc), round(uc)] == img[round(v), round(u)]
