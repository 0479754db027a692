"""bench.upscale on a tiny scene: every key for each model and variant, the ratios taken in the same call."""

from __future__ import annotations

import math

from bench import upscale as bench_upscale
from bench.ablation import HeldOutSet
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import generate_scenes


def test_keys_and_ratios(tmp_path):
    scenes = generate_scenes(tmp_path / "tiny", SynthConfig(views=3, height=64, width=96, seed=9301, lightings=1), 1)
    flat = bench_upscale.measure({"tiny": HeldOutSet(tuple(scenes), 3)}, tmp_path)
    for model in bench_upscale.MODELS:
        for variant, _, _ in bench_upscale.VARIANTS:
            key = f"upscale_tiny_{model}_{variant}"
            for suffix, _, _ in bench_upscale.METRICS:
                assert math.isfinite(flat[f"{key}_{suffix}"])
            assert flat[f"{key}_s_per_view"] >= flat[f"{key}_inner_forward_s_per_view"] > 0
        ratio = flat[f"upscale_tiny_{model}_ratio_abs_rel"]
        assert ratio == flat[f"upscale_tiny_{model}_x2_abs_rel"] / flat[f"upscale_tiny_{model}_x1_abs_rel"]
        edges = flat[f"upscale_tiny_{model}_edges_ratio_time"]
        assert edges == flat[f"upscale_tiny_{model}_x2_edges_s_per_view"] / flat[f"upscale_tiny_{model}_x1_s_per_view"]
    assert flat["upscale_tiny_x1_boundary_ra_over_cas"] == (flat["upscale_tiny_ramvsnet_x1_abs_rel_boundary"]
                                                            / flat["upscale_tiny_casmvsnet_x1_abs_rel_boundary"])
    # the two factors give different depths: the enlarged forward really ran
    assert flat["upscale_tiny_ramvsnet_x2_abs_rel"] != flat["upscale_tiny_ramvsnet_x1_abs_rel"]
