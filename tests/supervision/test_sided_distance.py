"""Sided distance: patch search against brute-force references and analytic surfaces."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ramvsnet.supervision.sided_distance import (
    distance_to_target,
    nearest_distance_bruteforce,
    sided_distance_exact,
    sided_distance_kdtree,
    sided_distance_patch,
)


def intrinsics(b: int, h: int, w: int, f: float = 50.0, dtype=torch.float64) -> torch.Tensor:
    k = torch.tensor([[f, 0.0, (w - 1) / 2], [0.0, f * 1.1, (h - 1) / 2], [0.0, 0.0, 1.0]], dtype=dtype)
    k = k.repeat(b, 1, 1)
    k[:, 0, 2] += torch.arange(b, dtype=dtype)  # samples differ
    return k


def rays_np(k: np.ndarray, h: int, w: int) -> np.ndarray:
    """(H, W, 3) rays K⁻¹[u, v, 1], independent of the library's back-projection."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    pix = np.stack([u, v, np.ones_like(u)], -1)
    return pix @ np.linalg.inv(k).T


def reference(depth, valid, k, hyp):
    """numpy brute force: unsigned distance and the (row, col) of the nearest GT pixel, per query."""
    b, d, h, w = hyp.shape
    dist = np.zeros((b, d, h, w))
    nn_rc = np.zeros((b, d, h, w, 2), dtype=np.int64)
    for i in range(b):
        r = rays_np(k[i].numpy(), h, w)
        pts = (r * depth[i].numpy()[..., None])[valid[i].numpy()]
        rc = np.argwhere(valid[i].numpy())
        q = hyp[i].numpy()[..., None] * r[None]  # (D, H, W, 3)
        all_d = np.linalg.norm(q[..., None, :] - pts, axis=-1)  # (D, H, W, N)
        idx = all_d.argmin(-1)
        dist[i] = np.take_along_axis(all_d, idx[..., None], -1)[..., 0]
        nn_rc[i] = rc[idx]
    return dist, nn_rc


def rough_scene(dtype=torch.float64, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    b, d, h, w = 2, 4, 14, 18
    depth = (100 + 20 * torch.rand(b, h, w, generator=g)).to(dtype)
    valid = torch.rand(b, h, w, generator=g) > 0.2
    hyp = (depth.unsqueeze(1) + 10 * torch.randn(b, d, h, w, generator=g, dtype=dtype)).to(dtype)
    return depth, valid, intrinsics(b, h, w, dtype=dtype), hyp


def test_exact_matches_numpy_bruteforce_and_kdtree():
    depth, valid, k, hyp = rough_scene()
    ref, _ = reference(depth, valid, k, hyp)
    exact = sided_distance_exact(depth, valid, k, hyp, chunk_elements=1000)
    tree = sided_distance_kdtree(depth, valid, k, hyp)
    m = exact.valid.numpy()
    np.testing.assert_allclose(np.abs(exact.distance.numpy())[m], ref[m], atol=1e-9)
    torch.testing.assert_close(tree.distance, exact.distance, atol=1e-9, rtol=0)
    assert torch.equal(tree.valid, exact.valid)


@pytest.mark.parametrize("dtype, atol", [(torch.float64, 1e-9), (torch.float32, 2e-3)])
def test_patch_equals_exact_where_nearest_point_is_inside_patch(dtype, atol):
    depth, valid, k, hyp = rough_scene(dtype)
    ref, nn_rc = reference(depth.double(), valid, k.double(), hyp.double())
    for size in (3, 5):
        patch = sided_distance_patch(depth, valid, k, hyp, patch_size=size)
        dist = np.abs(patch.distance.double().numpy())
        h, w = depth.shape[1:]
        rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        inside = (np.abs(nn_rc[..., 0] - rows) <= size // 2) & (np.abs(nn_rc[..., 1] - cols) <= size // 2)
        m = patch.valid.numpy()
        assert (m & inside).sum() > 50 and (m & ~inside).sum() > 10  # both cases occur
        np.testing.assert_allclose(dist[m & inside], ref[m & inside], atol=atol, rtol=0)
        assert (dist[m] >= ref[m] - atol).all()  # a min over a subset is never smaller
        assert (dist[m & ~inside] > ref[m & ~inside] + 1e-6).mean() > 0.9


def test_sign_in_front_positive_behind_negative():
    h, w = 9, 11
    k = intrinsics(1, h, w)
    k[:, 0, 2], k[:, 1, 2] = 5.0, 4.0  # the principal point is pixel (5, 4)
    depth = torch.full((1, h, w), 100.0, dtype=torch.float64)
    valid = torch.ones(1, h, w, dtype=torch.bool)
    hyp = torch.tensor([90.0, 100.0, 110.0], dtype=torch.float64).view(1, 3, 1, 1).expand(1, 3, h, w)
    for fn in (sided_distance_patch, sided_distance_exact):
        out = fn(depth, valid, k, hyp.contiguous())
        # On the optical axis the nearest point of the plane z = 100 is straight ahead/behind.
        torch.testing.assert_close(out.distance[0, :, 4, 5], torch.tensor([10.0, 0.0, -10.0], dtype=torch.float64))
        assert (out.distance[:, 0] > 0).all() and (out.distance[:, 2] < 0).all()
        # the exact search's ‖q‖² − 2 q·P + ‖P‖² cancels to a float64 round-off of ~1e-12 mm², whose square root
        # is ~1e-6 mm at 100 mm (1.35e-6 seen on an AMD EPYC; 0 on a Xeon)
        assert (out.distance[:, 1].abs() < 1e-5).all()


def test_invalid_centre_and_border_padding():
    h, w = 8, 10
    k = intrinsics(1, h, w)
    depth = torch.full((1, h, w), 100.0, dtype=torch.float64)
    valid = torch.ones(1, h, w, dtype=torch.bool)
    valid[0, 3, 4] = False
    depth[0, 3, 4] = float("nan")  # whatever is stored where invalid must not leak
    hyp = torch.full((1, 2, h, w), 100.0, dtype=torch.float64)
    hyp[:, 1] = 0.01  # near the camera centre: zero padding taken as points would give ≈ 0.01
    out = sided_distance_patch(depth, valid, k, hyp)
    assert not out.valid[0, :, 3, 4].any() and (out.distance[0, :, 3, 4] == 0).all()
    assert out.valid.sum() == 2 * (h * w - 1)
    assert torch.isfinite(out.distance).all()
    assert (out.distance[0, 1][out.valid[0, 1]] > 99).all()  # corner and edge pixels included


def test_patch_batched_chunked_and_dtype_consistent():
    depth, valid, k, hyp = rough_scene()
    full = sided_distance_patch(depth, valid, k, hyp)
    chunked = sided_distance_patch(depth, valid, k, hyp, chunk_planes=3)
    torch.testing.assert_close(chunked.distance, full.distance, atol=0, rtol=0)
    single = sided_distance_patch(depth[1:], valid[1:], k[1:], hyp[1:])
    torch.testing.assert_close(single.distance, full.distance[1:], atol=1e-12, rtol=0)
    f32 = sided_distance_patch(depth.float(), valid, k.float(), hyp.float())
    assert f32.distance.dtype == torch.float32
    torch.testing.assert_close(f32.distance.double(), full.distance, atol=2e-3, rtol=0)


def test_float32_accuracy_at_dtu_depths():
    """The stable form keeps float32 errors small at DTU scale (depth ~ 700 mm, sub-mm distances)."""
    h, w = 16, 20
    k = intrinsics(1, h, w, f=1400.0)
    depth = 700 + torch.linspace(0, 3, h * w, dtype=torch.float64).view(1, h, w)
    valid = torch.ones(1, h, w, dtype=torch.bool)
    hyp = depth.unsqueeze(1) + torch.tensor([-0.3, -0.01, 0.0, 0.02, 0.5], dtype=torch.float64).view(1, 5, 1, 1)
    ref = sided_distance_patch(depth, valid, k, hyp)
    f32 = sided_distance_patch(depth.float(), valid, k.float(), hyp.float())
    torch.testing.assert_close(f32.distance.double(), ref.distance, atol=2e-3, rtol=0)


def test_patch_size_validation():
    depth, valid, k, hyp = rough_scene()
    with pytest.raises(ValueError):
        sided_distance_patch(depth, valid, k, hyp, patch_size=4)
    with pytest.raises(ValueError):
        sided_distance_patch(depth, valid[:, :-1], k, hyp)


# ---- analytic smooth surfaces ----------------------------------------------------------------------------

H, W = 24, 28


def plane_scene():
    k = intrinsics(1, H, W, f=40.0)
    n = torch.tensor([0.35, -0.25, 1.0], dtype=torch.float64)
    n = n / n.norm()
    c = float(n @ torch.tensor([0.0, 0.0, 100.0], dtype=torch.float64))
    r = torch.from_numpy(rays_np(k[0].numpy(), H, W))  # (H, W, 3)
    depth = (c / (r @ n)).unsqueeze(0)

    def true_distance(q):  # q (..., 3)
        return (q @ n - c).abs()

    return k, r, depth, true_distance


def sphere_scene():
    k = intrinsics(1, H, W, f=40.0)
    centre = torch.tensor([5.0, -3.0, 200.0], dtype=torch.float64)
    radius = 110.0
    r = torch.from_numpy(rays_np(k[0].numpy(), H, W))
    a = (r * r).sum(-1)
    rc = r @ centre
    depth = ((rc - torch.sqrt(rc**2 - a * (centre @ centre - radius**2))) / a).unsqueeze(0)

    def true_distance(q):
        return ((q - centre).norm(dim=-1) - radius).abs()

    return k, r, depth, true_distance


def adjacent_spacing(points: torch.Tensor, patch_size: int) -> torch.Tensor:
    """(H, W) largest distance between horizontally or vertically adjacent back-projected pixels in each patch."""
    dx = (points[:, 1:] - points[:, :-1]).norm(dim=-1)
    dy = (points[1:] - points[:-1]).norm(dim=-1)
    s = torch.zeros(points.shape[:2], dtype=points.dtype)
    s[:, :-1] = torch.maximum(s[:, :-1], dx)
    s[:, 1:] = torch.maximum(s[:, 1:], dx)
    s[:-1] = torch.maximum(s[:-1], dy)
    s[1:] = torch.maximum(s[1:], dy)
    pooled = torch.nn.functional.max_pool2d(s[None, None], patch_size, 1, patch_size // 2)
    return pooled[0, 0]


@pytest.mark.parametrize("scene", [plane_scene, sphere_scene])
def test_patch_within_paper_bound_on_smooth_surfaces(scene):
    k, r, depth, true_distance = scene()
    valid = torch.ones(1, H, W, dtype=torch.bool)
    points = r * depth[0].unsqueeze(-1)
    spacing = adjacent_spacing(points, 5)  # (H, W)
    offsets = torch.tensor([-1.5, -0.7, -0.2, 0.0, 0.3, 0.8, 1.5], dtype=torch.float64)
    hyp = depth.unsqueeze(1) + offsets.view(1, -1, 1, 1) * spacing  # near the surface, in spacings
    out = sided_distance_patch(depth, valid, k, hyp, patch_size=5)
    q = hyp[0].unsqueeze(-1) * r.unsqueeze(0)  # (D, H, W, 3)
    true = true_distance(q)
    interior = torch.zeros(H, W, dtype=torch.bool)
    interior[3:-3, 3:-3] = True
    patch = out.distance[0].abs()
    assert (patch >= true - 1e-9).all()  # GT samples lie on the surface
    error_sq = (patch**2 - true**2)[:, interior]
    assert (error_sq < spacing[interior] ** 2).all()  # e² < d(p'_j, p'_{j+1})²
    assert (error_sq.max() > 1e-3)  # the test is not vacuous: sampling does cost something
    # Sign: in front of the surface (towards the camera) is positive.
    assert (out.distance[0, offsets < 0] > 0).all() and (out.distance[0, offsets > 0] < 0).all()


@pytest.mark.parametrize("scene", [plane_scene, sphere_scene])
def test_error_versus_exact_falls_with_patch_size(scene):
    k, r, depth, _ = scene()
    valid = torch.ones(1, H, W, dtype=torch.bool)
    valid[0, 10:13, 5:9] = False  # a hole
    offsets = torch.tensor([-12.0, -5.0, -2.0, 0.5, 3.0, 8.0], dtype=torch.float64)
    hyp = depth.unsqueeze(1) + offsets.view(1, -1, 1, 1)
    exact = sided_distance_exact(depth, valid, k, hyp).distance.abs()
    errors, previous = [], None
    for size in (1, 3, 5, 7, 9):
        patch = sided_distance_patch(depth, valid, k, hyp, patch_size=size).distance.abs()
        if previous is not None:
            assert (patch <= previous + 1e-12).all()  # a bigger patch is a superset: pointwise non-increasing
        previous = patch
        errors.append(float((patch - exact).mean()))
    assert all(a >= b for a, b in zip(errors, errors[1:]))
    assert errors[0] > 2 * errors[2] > 0  # k = 1 is clearly worse than k = 5


# ---- tanh target ------------------------------------------------------------------------------------------


def test_distance_to_target_range_and_theta_relation():
    spacing = 2.0
    scale = 10.0 * spacing  # sdf_scale_planes = 10
    d = torch.tensor([-1e6, -30.0, 0.0, 5.0, 1e6])
    s = distance_to_target(d, scale)
    assert (s.abs() <= 1).all() and (s[1:4].abs() < 1).all()
    torch.testing.assert_close(s, torch.tanh(d / scale))
    assert s[0] == -1 and s[-1] == 1 and s[2] == 0
    # θ = 0.1 keeps |distance| ≤ atanh(0.1)·τ_s ≈ 1.0034 spacings.
    limit = math.atanh(0.1) * 10.0
    assert 1.003 < limit < 1.004
    kept = distance_to_target(torch.tensor([1.003, -1.003]) * spacing, scale).abs() <= 0.1
    dropped = distance_to_target(torch.tensor([1.004, -1.004]) * spacing, scale).abs() <= 0.1
    assert kept.all() and not dropped.any()


def test_distance_to_target_per_sample_scale():
    d = torch.ones(2, 3, 4, 5)
    s = distance_to_target(d, torch.tensor([1.0, 2.0]))
    torch.testing.assert_close(s[0], torch.full((3, 4, 5), math.tanh(1.0)))
    torch.testing.assert_close(s[1], torch.full((3, 4, 5), math.tanh(0.5)))


def test_nearest_distance_bruteforce_known_answer():
    points = torch.tensor([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    queries = torch.tensor([[1.0, 0.0, 0.0], [9.0, 1.0, 0.0], [5.0, 0.0, 0.0]])
    out = nearest_distance_bruteforce(queries, points, chunk_elements=2)
    torch.testing.assert_close(out, torch.tensor([1.0, math.sqrt(2.0), 5.0], dtype=torch.float64))
