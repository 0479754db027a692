"""``infer --upscale``: the same weights on enlarged images, against the plain run, on ``bench.ablation``'s sets.

    python -m bench.upscale        # or: python -m bench.run upscale (merged into bench/results.json)

For each set, model (the bundled RA-MVSNet and CasMVSNet) and variant V of :data:`VARIANTS` (``x1``, ``x2``:
``upscale`` F = 1, 2; ``x2_edges``: ``upscale=2, upscale_at="edges"``), every scene of the set is run with
``infer``'s defaults and the variant's options and scored as ``bench.ablation`` scores it (pooled over the set's
views). Keys, for set S, model M and variant V:

- ``upscale_S_M_V_abs_rel`` (and ``_abs_rel_boundary``, ``_abs_rel_textureless``, ``_median_ae``): the depth
  metrics;
- ``upscale_S_M_V_s_per_view``: wall time of the ``infer`` calls (in-process, the whole pipeline call: loading,
  forwards, writing) per reference view; ``upscale_S_M_V_inner_forward_s_per_view`` is the forwards alone;
- ``upscale_S_M_ratio_abs_rel``, ``_ratio_median_ae``, ``_ratio_time``: ``x2`` over ``x1``, and
  ``upscale_S_M_edges_ratio_abs_rel`` (``_ratio_median_ae``, ``_ratio_time``): ``x2_edges`` over ``x1``, measured
  in this one call;
- ``upscale_S_V_boundary_ra_over_cas``: RA-MVSNet's boundary AbsRel over CasMVSNet's (below 1: RA-MVSNet ahead).

What it shows (bench/RESULTS.md, twenty-fourth session): enlarging helps where a stage's boundary halo, a few of
its cells wide, covers much of a small image (128×160, the half-size motorcycle), and costs textureless regions at
every size, whose texture the enlarged receptive field no longer spans; so it is an option, not the default. The
edge merge (twenty-fifth session) keeps most of the boundary gain and the plain run's textureless figures at
3.8–6.2× the time.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from bench.ablation import HeldOutSet, _scene_metrics, held_out_sets, infer_scenes
from ramvsnet.inference.run_folder import RunFolder

#: The sets measured: the two where enlarging helps most and the two where it costs most.
SETS = ("synthetic_128x160", "synthetic_256x320", "motorcycle", "motorcycle_half")
#: (name, upscale, upscale_at): the plain run first, the ratios' denominator.
VARIANTS = (("x1", 1, "all"), ("x2", 2, "all"), ("x2_edges", 2, "edges"))
#: {variant: the prefix of its ratio keys}.
RATIOS = {"x2": "", "x2_edges": "edges_"}
MODELS = ("ramvsnet", "casmvsnet")
METRICS = (("abs_rel", "all", "abs_rel"), ("abs_rel_boundary", "boundary", "abs_rel"),
           ("abs_rel_textureless", "textureless", "abs_rel"), ("median_ae", "all", "median_ae"))


def measure(sets: dict[str, HeldOutSet], work: Path, variants: tuple[tuple[str, int, str], ...] = VARIANTS,
            models: tuple[str, ...] = MODELS) -> dict[str, float]:
    """The keys of the module docstring for ``sets``, their run folders under ``work``."""
    flat: dict[str, float] = {}
    for name, held_out in sets.items():
        for model in models:
            for variant, factor, region in variants:
                start = time.perf_counter()
                runs = infer_scenes(held_out.scenes, work, f"{name}_{model}_{variant}", model=model,
                                    num_views=held_out.views, upscale=factor, upscale_at=region, **held_out.extra)
                wall = time.perf_counter() - start
                infos = [RunFolder.open(run).info() for run in runs]
                views = sum(len(info.view_ids) for info in infos)
                metrics = _scene_metrics(list(held_out.scenes), runs)
                key = f"upscale_{name}_{model}_{variant}"
                for suffix, region_name, metric in METRICS:
                    flat[f"{key}_{suffix}"] = float(metrics[region_name][metric])
                flat[f"{key}_s_per_view"] = wall / views
                flat[f"{key}_inner_forward_s_per_view"] = sum(i.timings_s["forward_s"] for i in infos) / views
            low = f"upscale_{name}_{model}_{variants[0][0]}"
            for variant, _, _ in variants[1:]:
                high, prefix = f"upscale_{name}_{model}_{variant}", f"upscale_{name}_{model}_{RATIOS[variant]}"
                flat[f"{prefix}ratio_abs_rel"] = flat[f"{high}_abs_rel"] / flat[f"{low}_abs_rel"]
                flat[f"{prefix}ratio_median_ae"] = flat[f"{high}_median_ae"] / flat[f"{low}_median_ae"]
                flat[f"{prefix}ratio_time"] = flat[f"{high}_s_per_view"] / flat[f"{low}_s_per_view"]
        if set(models) >= {"ramvsnet", "casmvsnet"}:
            for variant, _, _ in variants:
                flat[f"upscale_{name}_{variant}_boundary_ra_over_cas"] = (
                    flat[f"upscale_{name}_ramvsnet_{variant}_abs_rel_boundary"]
                    / flat[f"upscale_{name}_casmvsnet_{variant}_abs_rel_boundary"])
    return flat


def run() -> dict[str, float]:
    import torch

    torch.manual_seed(0)
    with tempfile.TemporaryDirectory(prefix="ramvsnet-upscale-") as tmp:
        work = Path(tmp)
        return measure(held_out_sets(work / "data", SETS), work)


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
