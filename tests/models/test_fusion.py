"""θ-fusion and the plain expectation against brute-force per-pixel references."""

from __future__ import annotations

import pytest
import torch

from ramvsnet.models.fusion import expected_depth, fuse_planes, fuse_planes_numpy, fusion_weights, theta_fusion


def _volumes(b: int = 2, d: int = 6, h: int = 3, w: int = 4, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    prob = torch.softmax(3.0 * torch.randn(b, d, h, w, generator=gen), dim=1)
    distance = torch.tanh(2.0 * torch.randn(b, d, h, w, generator=gen))
    start = 500.0 + 100.0 * torch.rand(b, 1, h, w, generator=gen)
    hyp = start + 2.5 * torch.arange(d, dtype=torch.float32).view(1, d, 1, 1)
    return prob, distance, hyp


def _brute_force(prob, distance, hyp, theta):
    b, d, h, w = prob.shape
    out = torch.zeros(b, h, w, dtype=torch.float64)
    for bi in range(b):
        for y in range(h):
            for x in range(w):
                kept = [i for i in range(d) if abs(float(distance[bi, i, y, x])) <= theta]
                planes = kept if kept else list(range(d))
                mass = sum(float(prob[bi, i, y, x]) for i in planes)
                out[bi, y, x] = sum(float(prob[bi, i, y, x]) * float(hyp[bi, i, y, x]) for i in planes) / mass
    return out


@pytest.mark.parametrize("theta", [0.1, 0.3, 0.7])
def test_fusion_matches_brute_force(theta):
    prob, distance, hyp = _volumes()
    got = theta_fusion(prob, distance, hyp, theta)
    assert got.shape == (2, 3, 4)
    torch.testing.assert_close(got.double(), _brute_force(prob, distance, hyp, theta), rtol=0, atol=1e-3)


def test_theta_one_equals_expectation_exactly():
    prob, distance, hyp = _volumes(seed=1)
    distance[:, 0] = 1.0  # tanh saturates to exactly 1 in float32: still kept
    distance[:, 1] = -1.0
    assert torch.equal(theta_fusion(prob, distance, hyp, 1.0), expected_depth(prob, hyp))


def test_expectation_is_probability_weighted_mean():
    prob, _, hyp = _volumes(seed=2)
    torch.testing.assert_close(expected_depth(prob, hyp), (prob * hyp).sum(1), rtol=1e-6, atol=1e-3)


def test_fallback_to_all_planes_when_none_kept():
    prob, distance, hyp = _volumes(seed=3)
    distance = torch.full_like(distance, 0.9)
    distance[0, :, 0, 0] = 0.0  # one pixel keeps everything, the rest keep nothing
    got = theta_fusion(prob, distance, hyp, 0.1)
    torch.testing.assert_close(got, expected_depth(prob, hyp))


def test_fallback_when_kept_planes_have_zero_probability():
    d = 4
    prob = torch.tensor([1.0, 0.0, 0.0, 0.0]).view(1, d, 1, 1)
    distance = torch.tensor([0.9, 0.0, 0.9, 0.9]).view(1, d, 1, 1)  # only a zero-probability plane is kept
    hyp = torch.tensor([10.0, 20.0, 30.0, 40.0]).view(1, d, 1, 1)
    assert float(theta_fusion(prob, distance, hyp, 0.1)) == pytest.approx(10.0)


def test_single_kept_plane_gives_its_depth():
    d = 5
    prob = torch.softmax(torch.randn(1, d, 1, 1), dim=1)
    distance = torch.tensor([0.8, 0.5, 0.05, -0.5, -0.8]).view(1, d, 1, 1)
    hyp = torch.arange(d, dtype=torch.float32).view(1, d, 1, 1) * 10 + 100
    assert float(theta_fusion(prob, distance, hyp, 0.1)) == pytest.approx(120.0)


@pytest.mark.parametrize("theta", [0.05, 0.1, 0.5, 1.0])
def test_depth_within_hypothesis_range_and_weights_normalised(theta):
    prob, distance, hyp = _volumes(b=1, d=8, h=5, w=7, seed=4)
    depth = theta_fusion(prob, distance, hyp, theta)
    assert bool((depth >= hyp.amin(1) - 1e-3).all()) and bool((depth <= hyp.amax(1) + 1e-3).all())
    weights = fusion_weights(prob, distance, theta)
    assert bool((weights >= 0).all())
    torch.testing.assert_close(weights.sum(1), torch.ones(1, 5, 7))


def test_invalid_theta_and_shapes_raise():
    prob, distance, hyp = _volumes()
    with pytest.raises(ValueError):
        theta_fusion(prob, distance, hyp, 0.0)
    with pytest.raises(ValueError):
        theta_fusion(prob, distance[:, :-1], hyp, 0.1)


def test_drop_fallback_gives_zero_weights_where_nothing_is_kept():
    prob, distance, hyp = _volumes()
    distance[:, :, 0, 0] = 0.9  # pixel (0, 0): no plane passes
    fused = fuse_planes(prob, distance, 0.3, fallback="drop")
    assert bool(fused.dropped[:, 0, 0].all())
    assert float(fused.weights[:, :, 0, 0].abs().sum()) == 0.0
    kept = ~fused.dropped
    torch.testing.assert_close(fused.weights.sum(1)[kept], torch.ones_like(fused.weights.sum(1)[kept]))
    # where something is kept, drop and all agree
    all_weights = fuse_planes(prob, distance, 0.3, fallback="all").weights
    torch.testing.assert_close(fused.weights.permute(0, 2, 3, 1)[kept], all_weights.permute(0, 2, 3, 1)[kept])


def test_guarded_rule_and_numpy_entry_point_agree_with_torch():
    prob, distance, hyp = _volumes(b=1)
    fused = fuse_planes(prob, distance, 0.3, "all", 0.2)
    expect_fallback = fused.kept_mass <= 0.2
    plain = expected_depth(prob, hyp)
    depth = (fused.weights * hyp).sum(1)
    torch.testing.assert_close(depth[expect_fallback], plain[expect_fallback])
    np_depth, np_mass, np_dropped = fuse_planes_numpy(prob[0].numpy(), distance[0].numpy(), hyp[0].numpy(), 0.3,
                                                      "all", 0.2)
    torch.testing.assert_close(torch.from_numpy(np_depth), depth[0])
    torch.testing.assert_close(torch.from_numpy(np_mass), fused.kept_mass[0])
    assert not np_dropped.any()
