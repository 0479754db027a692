"""Cost aggregation against brute-force references over stacked views, with and without invalid warps."""

from __future__ import annotations

import pytest
import torch

from ramvsnet.geometry.warping import WarpResult
from ramvsnet.models.cost_volume import AdaptiveAggregation, VarianceAggregation


def _views(n_src: int = 3, b: int = 2, c: int = 4, d: int = 5, h: int = 3, w: int = 6, invalid: bool = False):
    gen = torch.Generator().manual_seed(0)
    ref = torch.randn(b, c, h, w, generator=gen)
    warps = []
    for _ in range(n_src):
        feats = torch.randn(b, c, d, h, w, generator=gen)
        valid = torch.rand(b, d, h, w, generator=gen) > 0.3 if invalid else torch.ones(b, d, h, w, dtype=torch.bool)
        warps.append(WarpResult(features=feats * valid.unsqueeze(1), valid=valid))
    return ref, warps


def _clone(warps):
    return [WarpResult(w.features.clone(), w.valid.clone()) for w in warps]


def test_variance_equals_population_variance_over_all_views():
    ref, warps = _views()
    stacked = torch.stack([ref.unsqueeze(2).expand_as(warps[0].features)] + [w.features for w in warps])
    expect = stacked.var(dim=0, unbiased=False)
    for grad in (False, True):
        with torch.set_grad_enabled(grad):
            got = VarianceAggregation()(ref, iter(_clone(warps)))
        torch.testing.assert_close(got, expect, rtol=1e-5, atol=1e-5)


def test_variance_ignores_invalid_views_per_voxel():
    ref, warps = _views(invalid=True)
    b, c, d, h, w = warps[0].features.shape
    expect = torch.zeros(b, c, d, h, w)
    for bi in range(b):
        for di in range(d):
            for y in range(h):
                for x in range(w):
                    vals = [ref[bi, :, y, x]] + [wp.features[bi, :, di, y, x] for wp in warps if wp.valid[bi, di, y, x]]
                    expect[bi, :, di, y, x] = torch.stack(vals).var(dim=0, unbiased=False)
    with torch.no_grad():
        got = VarianceAggregation()(ref, iter(_clone(warps)))
    torch.testing.assert_close(got, expect, rtol=1e-5, atol=1e-5)


class _FixedWeights(AdaptiveAggregation):
    """Adaptive aggregation with a known weight per view (to check the arithmetic of eq. 3)."""

    def __init__(self, channels, weights, normalization="views"):
        super().__init__(channels, normalization=normalization)
        self.fixed = list(weights)

    def view_weights(self, squared_difference, valid=None):
        return torch.full_like(squared_difference[:, :1], self.fixed.pop(0))


def _weighted_sum(ref, warps, weights, normalization: str):
    """Brute force: Σᵢ wᵢ vᵢ (Vᵢ − V₀)² over the views, divided by Σᵢ vᵢ (eq. 3, at least 1), by Σᵢ wᵢ vᵢ, or by
    max(Σᵢ wᵢ vᵢ, Σᵢ vᵢ / 2)."""
    num = torch.zeros_like(warps[0].features)
    views = torch.zeros_like(warps[0].features[:, :1])
    weight_sum = torch.zeros_like(views)
    for wt, wp in zip(weights, warps):
        v = wp.valid.unsqueeze(1).float()
        num += wt * v * (wp.features - ref.unsqueeze(2)) ** 2
        views += v
        weight_sum += wt * v
    if normalization == "views":
        return num / views.clamp_min(1)
    den = weight_sum if normalization == "weights" else torch.maximum(weight_sum, views / 2)
    return torch.where(den > 0, num / den.clamp_min(1e-12), torch.zeros_like(num))


@pytest.mark.parametrize("normalization", ["views", "weights", "weights_floor"])
@pytest.mark.parametrize("weights", [[0.2, 0.5, 0.9], [0.1, 0.2, 0.3], [0.9]])
def test_adaptive_with_known_weights_and_masks(normalization, weights):
    """normalization "views" is eq. 3; "weights" the weighted mean of the valid views; "weights_floor" the weighted
    mean where the mean weight is ≥ ½ and twice eq. 3 below (both sides of the floor, and one source view)."""
    ref, warps = _views(invalid=True)
    warps = warps[:len(weights)]
    expect = _weighted_sum(ref, warps, weights, normalization)
    for grad in (False, True):
        with torch.set_grad_enabled(grad):
            got = _FixedWeights(4, weights, normalization)(ref, iter(_clone(warps)))
        torch.testing.assert_close(got, expect, rtol=1e-5, atol=1e-5)


def test_floored_normalisation_is_twice_eq3_under_low_weights_and_the_weighted_mean_above():
    ref, warps = _views(invalid=False)
    with torch.no_grad():
        low = [_FixedWeights(4, [0.1, 0.2, 0.3], kind)(ref, iter(_clone(warps))) for kind in ("views", "weights_floor")]
        high = [_FixedWeights(4, [0.6, 0.7, 0.8], kind)(ref, iter(_clone(warps)))
                for kind in ("weights", "weights_floor")]
    torch.testing.assert_close(low[1], 2 * low[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(high[1], high[0], rtol=1e-5, atol=1e-6)


def test_weights_normalisation_ignores_a_common_scale_of_the_weights():
    ref, warps = _views(invalid=True)
    weights = [0.2, 0.5, 0.9]
    expect = _weighted_sum(ref, warps, weights, "weights")
    # scaling every weight by the same factor leaves the cost as it is (eq. 3 would scale it)
    with torch.no_grad():
        scaled = _FixedWeights(4, [w / 4 for w in weights], "weights")(ref, iter(_clone(warps)))
        eq3 = _FixedWeights(4, [w / 4 for w in weights])(ref, iter(_clone(warps)))
        eq3_full = _FixedWeights(4, weights)(ref, iter(_clone(warps)))
    torch.testing.assert_close(scaled, expect, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(eq3 * 4, eq3_full, rtol=1e-5, atol=1e-5)


def test_adaptive_rejects_an_unknown_normalization():
    with pytest.raises(ValueError, match="normalization"):
        AdaptiveAggregation(4, normalization="mean")


def test_adaptive_all_valid_is_mean_over_sources_and_learned_weights_in_unit_interval():
    ref, warps = _views()
    got = _FixedWeights(4, [1.0, 1.0, 1.0])(ref, iter(_clone(warps)))
    expect = torch.stack([(w.features - ref.unsqueeze(2)) ** 2 for w in warps]).mean(0)
    torch.testing.assert_close(got, expect, rtol=1e-5, atol=1e-5)
    agg = AdaptiveAggregation(4).eval()
    with torch.no_grad():
        wts = agg.view_weights((warps[0].features - ref.unsqueeze(2)) ** 2)
    assert wts.shape == (2, 1, 5, 3, 6) and bool((wts > 0).all()) and bool((wts < 1).all())


def test_aggregation_gradients_reach_reference_and_sources():
    ref, warps = _views(n_src=2)
    ref.requires_grad_(True)
    for w in warps:
        w.features.requires_grad_(True)
    for agg in (VarianceAggregation(), AdaptiveAggregation(4), AdaptiveAggregation(4, normalization="weights")):
        ref.grad = None
        agg(ref, iter(warps)).sum().backward()
        assert ref.grad is not None and float(ref.grad.abs().sum()) > 0
        assert all(float(w.features.grad.abs().sum()) > 0 for w in warps)
