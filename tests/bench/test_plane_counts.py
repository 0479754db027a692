"""bench.plane_counts on a tiny size: every key is there and finite, the references spread over the views, and the
rule never goes below the trained count."""

from __future__ import annotations

import math

from bench import plane_counts as pc


def test_references_spread_over_the_views():
    assert pc.spread_references([0, 1, 2, 3, 4, 5, 6, 7], 4) == (0, 2, 4, 6)
    assert pc.spread_references([0, 1, 2], 4) is None
    assert pc.spread_references([0, 1, 2], None) is None


def test_a_tiny_run_gives_every_key():
    size = pc.SizeSet(64, 96, scenes=1, views=3, seed=9100, references=2)
    out = pc.run(sizes=[size], models=["casmvsnet"])
    prefix = "planes_dtu_64x96"
    assert out[f"{prefix}_rule_n1"] >= pc.trained_planes("casmvsnet")[0]
    for choice in ("trained", "rule"):
        for metric in ("abs_rel", "median_ae", "within_1pct", "forward_s_per_view", "abs_rel_unoccluded",
                       "median_ae_unoccluded", "occluded_share"):
            value = out[f"{prefix}_casmvsnet_{choice}_{metric}"]
            assert math.isfinite(value) and value >= 0
        occluded = out[f"{prefix}_casmvsnet_{choice}_abs_rel_occluded"]  # undefined where nothing is occluded
        assert (math.isfinite(occluded) and occluded >= 0) or out[f"{prefix}_casmvsnet_{choice}_occluded_share"] == 0
    assert len(out) == 1 + 2 * 9
