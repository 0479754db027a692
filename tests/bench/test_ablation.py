"""bench.ablation's 512×640 capture row on tiny captures: both bundled models, pooled over two captures' SfM points."""

from __future__ import annotations

from bench import ablation, colmap_capture


def test_the_large_capture_row_pools_two_captures_for_both_models(tmp_path, monkeypatch):
    monkeypatch.setattr(colmap_capture, "LARGE_SIZE", (64, 96))
    monkeypatch.setattr(colmap_capture, "LARGE_SEEDS", (9401, 9402))
    table, flat = ablation._colmap_captures_large(tmp_path)
    assert table.splitlines()[0].startswith("| colmap_capture_64x96 | model |")
    assert set(flat) == {f"ablation_colmap_capture_64x96_{model}_{key}" for model in ("ramvsnet", "casmvsnet")
                         for key in ("abs_rel", "median_rel", "within_1pct")}
    assert all(0 < flat[f"ablation_colmap_capture_64x96_{m}_median_rel"] < 0.5 for m in ("ramvsnet", "casmvsnet"))
    ra, cas = (flat[f"ablation_colmap_capture_64x96_{m}_abs_rel"] for m in ("ramvsnet", "casmvsnet"))
    assert ra != cas
    runs = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("colmap_capture_64x96_ramvsnet"))
    assert len(runs) == 2  # one run folder per capture, though both captures import as .../scene
