"""bench.feature_reuse on a tiny scene: every key is there and finite, and reuse computes fewer feature maps."""

from __future__ import annotations

import math

from bench import feature_reuse as fr


def test_a_tiny_run_gives_every_key():
    out = fr.run(views=6, height=64, width=96, repeats=1)
    for mode in ("reuse", "per_forward"):
        for figure in ("command_s_per_view", "inner_forward_s_per_view", "peak_rss_mb"):
            value = out[f"infer_{mode}_{figure}_64x96"]
            assert math.isfinite(value) and value > 0
    assert 1.0 <= out["infer_reuse_feature_maps_per_reference"] < fr.NUM_VIEWS
    assert out["ratio_infer_reuse_over_per_forward_command"] > 0
    assert len(out) == 2 * 3 + 3
