"""What Algorithm 1's dropping does to the fused point cloud (issue 16, item 2).

Held-out capture-like synthetic scenes as in ``bench.ablation`` (``SCENES`` scenes × 10 views at 256×320, seed 1000,
``--realistic --rig dtu-varied``), the shipped RA-MVSNet at the paper's θ = 0.1 (last stage) with
``fusion_fallback="all"`` (pixels without a kept plane use all planes) and ``"drop"`` (they get no depth and zero
confidence, as in Algorithm 1), and at the shipped θ = 1 (nothing dropped) for reference. Each run is fused with
``ramvsnet fuse``'s defaults and scored:

* the cloud against the GT cloud (DTU protocol: accuracy, completeness, overall, scene units);
* the depth of the fused pixels (the depth each view contributes to the cloud) against GT, overall and per region:
  AbsRel over fused pixels, the share of fused pixels off by more than 1 % (outliers), and the share of GT pixels
  fused (completeness in the image).

``python -m bench.fallback_points`` prints a markdown table and the JSON of ``fallback_points_<variant>_<metric>``.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

SCENES = 3
VARIANTS = (("theta0.1_all", {"theta": 0.1, "fusion_stages": "last", "fusion_fallback": "all"}),
            ("theta0.1_drop", {"theta": 0.1, "fusion_stages": "last", "fusion_fallback": "drop"}),
            ("theta1", {"theta": 1.0}))


def _fused_depth_scores(cloud, scene) -> dict[str, dict[str, float]]:
    """Per region: AbsRel over fused pixels, outlier share (> 1 % relative error) and share of GT pixels fused."""
    from ramvsnet.evaluation.run_depth import REGIONS

    errors: dict[str, list[np.ndarray]] = {name: [] for name in ("all", *REGIONS)}
    fused: dict[str, list[int]] = {name: [0, 0] for name in ("all", *REGIONS)}
    for index, view_id in enumerate(sorted(scene.views)):
        view = scene.views[view_id]
        gt = view.load_depth()
        depth, kept = cloud.depths[index], cloud.masks[index]
        boundary, flat = view.load_boundary(), view.load_textureless()
        valid = gt > 0
        regions = {"all": valid, "boundary": valid & boundary, "textureless": valid & flat,
                   "other": valid & ~boundary & ~flat}
        for name, region in regions.items():
            chosen = region & kept
            errors[name].append(np.abs(depth[chosen] - gt[chosen]) / gt[chosen])
            fused[name][0] += int(chosen.sum())
            fused[name][1] += int(region.sum())
    scores = {}
    for name, parts in errors.items():
        rel = np.concatenate(parts)
        scores[name] = {"abs_rel": float(rel.mean()) if rel.size else float("nan"),
                        "outliers_1pct": float((rel > 0.01).mean()) if rel.size else float("nan"),
                        "fused_share": fused[name][0] / max(fused[name][1], 1)}
    return scores


def run() -> dict[str, float]:
    from bench.ablation import REALISTIC, SEED
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.pipeline import EvalConfig, FuseConfig, InferConfig, evaluate, fuse, infer
    from ramvsnet.synth.config import SynthConfig
    from ramvsnet.synth.scene_writer import generate_scenes

    flat: dict[str, float] = {}
    table = ["| variant | points | accuracy | completeness | overall | fused AbsRel | outliers > 1 % | "
             "boundary fused AbsRel | boundary outliers | boundary fused share | all fused share |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory(prefix="ramvsnet-fallback-") as tmp:
        root = Path(tmp)
        config = SynthConfig(views=10, height=256, width=320, seed=SEED, lightings=1, **REALISTIC)
        scenes = sorted(generate_scenes(root / "scenes", config, SCENES))
        for name, options in VARIANTS:
            totals = {"points": 0.0, "accuracy": 0.0, "completeness": 0.0, "overall": 0.0}
            pooled: dict[str, dict[str, list[float]]] = {}
            for scene_root in scenes:
                out = root / f"{name}_{scene_root.name}"
                infer(scene_root, out, InferConfig(num_views=5, overwrite=True, progress=False, **options))
                fused = fuse(out, FuseConfig(progress=False))
                metrics = evaluate(out, EvalConfig()).points_dtu
                totals["points"] += metrics.pred_points
                for key in ("accuracy", "completeness", "overall"):
                    totals[key] += getattr(metrics, key) / len(scenes)
                for region, values in _fused_depth_scores(fused.cloud, load_scene_folder(scene_root)).items():
                    for key, value in values.items():
                        pooled.setdefault(region, {}).setdefault(key, []).append(value)
            for key, value in totals.items():
                flat[f"fallback_points_{name}_{key}"] = value
            for region, values in pooled.items():
                for key, parts in values.items():
                    flat[f"fallback_points_{name}_{region}_{key}"] = float(np.mean(parts))
            prefix = f"fallback_points_{name}_"
            row = {key[len(prefix):]: value for key, value in flat.items() if key.startswith(prefix)}
            get = row.__getitem__
            table.append(f"| {name} | {int(get('points'))} | {get('accuracy'):.3f} | {get('completeness'):.3f} | "
                         f"{get('overall'):.3f} | {get('all_abs_rel'):.4f} | {get('all_outliers_1pct'):.3f} | "
                         f"{get('boundary_abs_rel'):.4f} | {get('boundary_outliers_1pct'):.3f} | "
                         f"{get('boundary_fused_share'):.3f} | {get('all_fused_share'):.3f} |")
    print("\n".join(table), file=sys.stderr)
    return flat


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
