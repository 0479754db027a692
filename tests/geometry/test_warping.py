"""Tests for ramvsnet.geometry.warping: known answers, a rendered textured plane, a plane sweep, masking."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import skimage.data
import torch

from ramvsnet.geometry.hypotheses import stage1_hypotheses
from ramvsnet.geometry.projection import scale_intrinsics_for_stride
from ramvsnet.geometry.warping import homography_warp
from tests.geometry.cameras import extrinsics, intrinsics, random_extrinsics, random_intrinsics, rotation

H, W = 36, 48  # non-square reference grid


def _t(a: np.ndarray, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    return torch.tensor(np.asarray(a), dtype=dtype)


def _texture() -> np.ndarray:
    """(H, W) float32 real texture (skimage's camera) stretched to [0, 1], smoothed by σ = 1 pixel so that
    bilinear resampling (twice: rendering and warping) stays accurate."""
    img = cv2.resize(skimage.data.camera().astype(np.float32), (W, H), interpolation=cv2.INTER_AREA)
    img = (img - img.min()) / (img.max() - img.min())
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def _render_plane(texture: np.ndarray, k_ref: np.ndarray, k_src: np.ndarray, rel: np.ndarray,
                  plane_depth: float) -> np.ndarray:
    """Source image of the plane z = plane_depth (reference frame) textured with the reference image.

    Inverse mapping: each source pixel's ray is intersected with the plane, the hit is projected into the
    reference image and looked up with cv2.remap (bilinear, pixel centres at integers; black outside).
    """
    rot, t = rel[:3, :3], rel[:3, 3]
    vs, us = np.mgrid[0:H, 0:W].astype(np.float64)
    rays_src = np.linalg.solve(k_src, np.stack([us.ravel(), vs.ravel(), np.ones(H * W)]))
    dirs = rot.T @ rays_src  # ray directions in the reference frame
    origin = -rot.T @ t  # source centre in the reference frame
    lam = (plane_depth - origin[2]) / dirs[2]
    hits = origin[:, None] + lam * dirs
    pix = k_ref @ hits
    map_u = (pix[0] / pix[2]).reshape(H, W).astype(np.float32)
    map_v = (pix[1] / pix[2]).reshape(H, W).astype(np.float32)
    return cv2.remap(texture, map_u, map_v, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=0.0)


def _pair() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reference camera at the origin; source camera moved sideways, slightly rotated, verging on the plane."""
    k_ref = intrinsics(50.0, 52.0, 23.5, 17.5)
    k_src = intrinsics(48.0, 49.0, 24.2, 18.1)
    e_ref = np.eye(4)
    e_src = extrinsics(rotation(0.02, -0.06, 0.03), np.array([0.8, 0.1, 0.02]))
    return k_ref, k_src, e_ref, e_src


def _warp_images(src: np.ndarray, k_ref, k_src, e_ref, e_src, depths: torch.Tensor):
    return homography_warp(_t(src, torch.float32)[None, None], _t(k_src)[None], _t(e_src)[None],
                           _t(k_ref)[None], _t(e_ref)[None], depths)


def test_textured_plane_is_reproduced_at_true_depth_only() -> None:
    texture = _texture()
    k_ref, k_src, e_ref, e_src = _pair()
    true_depth = 4.0
    src = _render_plane(texture, k_ref, k_src, e_src @ np.linalg.inv(e_ref), true_depth)
    depths = torch.tensor([true_depth, true_depth * 1.25, true_depth * 0.8]).view(1, 3, 1, 1).expand(1, 3, H, W)
    out = _warp_images(src, k_ref, k_src, e_ref, e_src, depths)
    assert out.features.shape == (1, 1, 3, H, W) and out.valid.shape == (1, 3, H, W)
    interior = torch.zeros(H, W, dtype=torch.bool)
    interior[2:-2, 2:-2] = True  # remap's black border bleeds one pixel in
    errors = []
    for i in range(3):
        mask = out.valid[0, i] & interior
        assert mask.float().mean() > 0.5
        errors.append((out.features[0, 0, i] - torch.tensor(texture)).abs()[mask].mean().item())
    assert errors[0] < 0.012, errors  # bilinear resampling error only (measured 0.007)
    assert min(errors[1:]) > 5 * errors[0], errors  # measured 0.056 and 0.072


def test_plane_sweep_picks_true_depth_for_most_pixels() -> None:
    texture = _texture()
    k_ref, k_src, e_ref, e_src = _pair()
    e_src2 = extrinsics(rotation(-0.03, 0.05, 0.0), np.array([-0.3, 0.25, 0.0]))
    d_min, d_max, num, true_index = 3.0, 5.0, 11, 4
    hyps = stage1_hypotheses(torch.tensor([d_min]), torch.tensor([d_max]), num, H, W)
    true_depth = hyps[0, true_index, 0, 0].item()
    ssd = torch.zeros(num, H, W)
    count = torch.zeros(num, H, W)
    for e in (e_src, e_src2):
        src = _render_plane(texture, k_ref, k_src, e @ np.linalg.inv(e_ref), true_depth)
        out = _warp_images(src, k_ref, k_src, e_ref, e, hyps)
        diff = (out.features[0, 0] - torch.tensor(texture)) ** 2
        ssd += torch.where(out.valid[0], diff, torch.zeros_like(diff))
        count += out.valid[0].float()
    cost = torch.nn.functional.avg_pool2d((ssd / count.clamp(min=1))[None], 5, 1, 2)[0]
    cost = torch.where(count > 0, cost, torch.full_like(cost, float("inf")))
    winner = cost.argmin(dim=0)
    fraction = (winner == true_index).float()[4:-4, 4:-4].mean().item()
    assert fraction > 0.8, fraction


def test_integer_shift_returns_pixels_exactly_and_half_shift_averages() -> None:
    """Pure x translation: at depth d the source pixel is u + fx·tx/d; sampling at integers must be exact."""
    rng = np.random.default_rng(0)
    feats = torch.tensor(rng.normal(size=(1, 3, 5, 7)))
    k = _t(intrinsics(10.0, 10.0, 3.0, 2.0))[None]
    e_src = _t(extrinsics(np.eye(3), np.array([1.0, 0.0, 0.0])))[None]  # source pixel = ref pixel + 10 / d
    depths = torch.tensor([5.0, 20.0, 10.0 / 3.0], dtype=torch.float64).view(1, 3, 1, 1).expand(1, 3, 5, 7)
    out = homography_warp(feats, k, e_src, k, torch.eye(4, dtype=torch.float64)[None], depths)
    # d = 5: shift 2 pixels exactly.
    assert torch.equal(out.valid[0, 0, :, :5], torch.ones(5, 5, dtype=torch.bool))
    assert not out.valid[0, 0, :, 5:].any()
    torch.testing.assert_close(out.features[0, :, 0, :, :5], feats[0, :, :, 2:], atol=1e-12, rtol=0)
    assert torch.all(out.features[0, :, 0, :, 5:] == 0)
    # d = 20: shift half a pixel, bilinear average of the two neighbours.
    torch.testing.assert_close(out.features[0, :, 1, :, :6], 0.5 * (feats[0, :, :, :6] + feats[0, :, :, 1:]))
    assert not out.valid[0, 1, :, 6].any()
    # d = 10/3: shift 3 pixels (float round-off at the border must not drop the last valid column).
    assert out.valid[0, 2, :, :4].all() and not out.valid[0, 2, :, 4:].any()
    torch.testing.assert_close(out.features[0, :, 2, :, :4], feats[0, :, :, 3:])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_identity_warp_returns_input(dtype: torch.dtype) -> None:
    rng = np.random.default_rng(1)
    b, c, h, w = 2, 4, 6, 9
    feats = torch.tensor(rng.normal(size=(b, c, h, w)), dtype=dtype)
    k = torch.stack([_t(random_intrinsics(rng, w, h), dtype) for _ in range(b)])
    e = torch.stack([_t(random_extrinsics(rng), dtype) for _ in range(b)])
    depths = torch.tensor(rng.uniform(1.0, 9.0, (b, 3, h, w)), dtype=dtype)
    out = homography_warp(feats, k, e, k, e, depths)
    assert out.features.dtype == dtype
    assert out.valid.all()
    expected = feats[:, :, None].expand(-1, -1, 3, -1, -1)
    tol = 1e-5 if dtype == torch.float32 else 1e-10
    torch.testing.assert_close(out.features, expected, atol=tol, rtol=tol)


def test_points_behind_source_camera_are_masked_and_zero() -> None:
    """Source camera 3 units ahead of the reference, same orientation: depths < 3 lie behind it."""
    h, w = 8, 10
    feats = torch.rand(1, 2, h, w, dtype=torch.float64) + 1.0  # strictly positive everywhere
    k = _t(intrinsics(8.0, 8.0, 4.5, 3.5))[None]
    e_src = _t(extrinsics(np.eye(3), np.array([0.0, 0.0, -3.0])))[None]
    depths = torch.tensor([1.0, 2.0, 3.0, 5.0]).view(1, 4, 1, 1).expand(1, 4, h, w)
    out = homography_warp(feats, k, e_src, k, torch.eye(4, dtype=torch.float64)[None], depths)
    for i in range(3):  # behind (1, 2) and exactly on the camera plane (3)
        assert not out.valid[0, i].any()
        assert torch.all(out.features[0, :, i] == 0)
    # The naive projection of the behind points lands (mirrored) inside the image: the mask is what saves us.
    u = torch.arange(w, dtype=torch.float64)
    naive_u = (u - 4.5) * 2.0 / (2.0 - 3.0) + 4.5
    assert ((naive_u >= 0) & (naive_u <= w - 1)).any()
    # In front (d = 5): source pixel = c + (u − c)·5/2, central pixels valid and sampled.
    assert out.valid[0, 3, 3, 4] and out.valid[0, 3, 3, 5]
    assert torch.all(out.features[0, :, 3][:, out.valid[0, 3]] > 0)
    assert torch.all(out.features[0, :, 3][:, ~out.valid[0, 3]] == 0)


def _bilinear_zero_pad(img: np.ndarray, u: float, v: float) -> np.ndarray:
    """Brute-force bilinear sample of (C, H, W) at (u, v), zero outside."""
    c, h, w = img.shape
    u0, v0 = int(np.floor(u)), int(np.floor(v))
    out = np.zeros(c)
    for dv in (0, 1):
        for du in (0, 1):
            uu, vv = u0 + du, v0 + dv
            weight = (1 - abs(u - uu)) * (1 - abs(v - vv))
            if 0 <= uu < w and 0 <= vv < h:
                out += weight * img[:, vv, uu]
    return out


def test_random_cameras_match_brute_force_reference_with_different_source_size() -> None:
    rng = np.random.default_rng(2)
    b, c, h, w, hs, ws, d = 2, 3, 4, 5, 7, 9, 3
    feats = rng.normal(size=(b, c, hs, ws))
    k_ref = np.stack([random_intrinsics(rng, w, h) for _ in range(b)])
    k_src = np.stack([random_intrinsics(rng, ws, hs) for _ in range(b)])
    e_ref = np.stack([random_extrinsics(rng, 0.03, 0.05) for _ in range(b)])
    e_src = np.stack([random_extrinsics(rng, 0.03, 0.05) for _ in range(b)])
    depths = rng.uniform(2.0, 6.0, (b, d, h, w))
    out = homography_warp(_t(feats), _t(k_src), _t(e_src), _t(k_ref), _t(e_ref), _t(depths))
    n_valid = 0
    for i in range(b):
        rel = e_src[i] @ np.linalg.inv(e_ref[i])
        for j in range(d):
            for v in range(h):
                for u in range(w):
                    p = np.linalg.solve(k_ref[i], [u, v, 1.0]) * depths[i, j, v, u]
                    q = k_src[i] @ (rel[:3, :3] @ p + rel[:3, 3])
                    us, vs = q[0] / q[2], q[1] / q[2]
                    inside = q[2] > 0 and 0 <= us <= ws - 1 and 0 <= vs <= hs - 1
                    assert bool(out.valid[i, j, v, u]) == inside
                    expected = _bilinear_zero_pad(feats[i], us, vs) if inside else np.zeros(c)
                    np.testing.assert_allclose(out.features[i, :, j, v, u].numpy(), expected, atol=1e-9)
                    n_valid += inside
    assert 0.2 * b * d * h * w < n_valid < b * d * h * w  # both cases are exercised


def test_float32_matches_float64_and_stride_scaled_source() -> None:
    """Source features at half resolution (stride-2 intrinsics) of the same camera: same answer in both dtypes."""
    rng = np.random.default_rng(3)
    feats = rng.normal(size=(1, 2, 9, 12))
    k_full = intrinsics(20.0, 20.0, 11.0, 8.0)
    e_ref = random_extrinsics(rng, 0.1, 0.2)
    e_src = random_extrinsics(rng, 0.1, 0.2)
    depths = rng.uniform(3.0, 5.0, (1, 4, 18, 24))
    args = (_t(scale_intrinsics_for_stride(k_full, 2))[None], _t(e_src)[None], _t(k_full)[None], _t(e_ref)[None])
    out64 = homography_warp(_t(feats), *args, _t(depths))
    out32 = homography_warp(_t(feats, torch.float32), *[a.float() for a in args], _t(depths, torch.float32))
    assert out32.features.dtype == torch.float32
    assert torch.equal(out32.valid, out64.valid)
    torch.testing.assert_close(out32.features.double(), out64.features, atol=1e-4, rtol=1e-4)


def test_autocast_keeps_geometry_in_float32() -> None:
    rng = np.random.default_rng(4)
    feats = torch.tensor(rng.normal(size=(1, 2, 6, 8)), dtype=torch.float32)
    k = _t(random_intrinsics(rng, 8, 6), torch.float32)[None]
    e_ref = _t(random_extrinsics(rng, 0.1, 0.2), torch.float32)[None]
    e_src = _t(random_extrinsics(rng, 0.1, 0.2), torch.float32)[None]
    depths = torch.tensor(rng.uniform(3.0, 5.0, (1, 3, 6, 8)), dtype=torch.float32)
    plain = homography_warp(feats, k, e_src, k, e_ref, depths)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        auto = homography_warp(feats, k, e_src, k, e_ref, depths)
    assert auto.features.dtype == torch.float32
    assert torch.equal(auto.valid, plain.valid)
    torch.testing.assert_close(auto.features, plain.features)


def test_gradcheck_wrt_source_features_and_finite_depth_gradient() -> None:
    rng = np.random.default_rng(5)
    feats = torch.tensor(rng.normal(size=(2, 2, 3, 4)), requires_grad=True)
    k_ref = torch.stack([_t(random_intrinsics(rng, 4, 3)) for _ in range(2)])
    k_src = torch.stack([_t(random_intrinsics(rng, 4, 3)) for _ in range(2)])
    e_ref = torch.stack([_t(random_extrinsics(rng, 0.05, 0.1)) for _ in range(2)])
    e_src = torch.stack([_t(random_extrinsics(rng, 0.05, 0.1)) for _ in range(2)])
    depths = torch.tensor(rng.uniform(-1.0, 5.0, (2, 2, 3, 4)), requires_grad=True)  # some behind the camera

    def fn(f: torch.Tensor) -> torch.Tensor:
        return homography_warp(f, k_src, e_src, k_ref, e_ref, depths.detach()).features

    assert torch.autograd.gradcheck(fn, (feats,))
    out = homography_warp(feats, k_src, e_src, k_ref, e_ref, depths)
    out.features.sum().backward()
    assert torch.isfinite(depths.grad).all()


def test_shape_mismatch_raises() -> None:
    with pytest.raises(ValueError):
        homography_warp(torch.zeros(2, 1, 4, 4), torch.eye(3)[None], torch.eye(4)[None], torch.eye(3)[None],
                        torch.eye(4)[None], torch.ones(2, 3, 4, 4))


def test_opencv_sampler_matches_grid_sample_within_its_weight_quantisation() -> None:
    """cv2.remap quantises bilinear weights to 1/32 px: values agree with grid_sample to the feature change over
    1/64 px; validity and the zeros outside (behind the camera, off the image) are identical."""
    from ramvsnet.geometry.warping import homography_warp as warp

    gen = torch.Generator().manual_seed(3)
    b, c, h, w, d = 2, 8, 24, 40, 5
    # Smooth features (a few cycles across the map), so the 1/64-px bound is meaningful.
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32),
                            indexing="ij")
    phases = torch.rand(b, c, 1, 1, generator=gen) * 6.28
    feats = torch.sin(xx / 4.0 + phases) * torch.cos(yy / 5.0 + phases)
    k = torch.tensor([[30.0, 0.0, 19.5], [0.0, 30.0, 11.5], [0.0, 0.0, 1.0]]).expand(b, 3, 3)
    ref_e = torch.eye(4).expand(b, 4, 4).clone()
    src_e = torch.eye(4).expand(b, 4, 4).clone()
    src_e[:, 0, 3] = torch.tensor([-40.0, 25.0])
    depth = torch.linspace(300.0, 900.0, d).view(1, d, 1, 1).expand(b, d, h, w)
    with torch.inference_mode():
        exact = warp(feats, k, src_e, k, ref_e, depth, sampler="torch")
        fast = warp(feats.contiguous(memory_format=torch.channels_last), k, src_e, k, ref_e, depth, sampler="opencv")
    assert torch.equal(exact.valid, fast.valid)
    assert exact.valid.float().mean() > 0.3
    max_slope = 1.0 / 4.0 + 1.0 / 5.0  # |∂f/∂x| + |∂f/∂y| bound of the features above, per pixel
    assert (fast.features - exact.features).abs().max() <= max_slope / 64 + 1e-4
    assert torch.all(fast.features[~exact.valid.unsqueeze(1).expand_as(fast.features)] == 0)


def test_opencv_sampler_refuses_autograd() -> None:
    feats = torch.rand(1, 2, 8, 8, requires_grad=True)
    k = torch.tensor([[8.0, 0, 3.5], [0, 8.0, 3.5], [0, 0, 1]])[None]
    e = torch.eye(4)[None]
    with pytest.raises(ValueError, match="opencv"):
        homography_warp(feats, k, e, k, e, torch.full((1, 2, 8, 8), 10.0), sampler="opencv")
