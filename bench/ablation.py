"""RA-MVSNet against the CasMVSNet baseline on data never seen in training (issue 4's ablation).

Held-out synthetic scenes: ``ramvsnet synth`` with seed 1000 (the shipped weights were trained on seed 0 scenes),
``SCENES`` scenes of ``VIEWS`` views at 128×160 (the training resolution) and at 256×320; and the real Middlebury
motorcycle pair (``ramvsnet sample motorcycle``; 2 views, 500×741, depths about 0.6–3 m, so both far outside the
synthetic training data). Both models run with their bundled weights, N = 5 views (2 on the motorcycle), θ as in
their config, plus RA-MVSNet at the paper's θ = 0.1 (row ``ramvsnet_theta0.1``); depth metrics over all GT pixels
and per region (boundary, textureless, other; the motorcycle's masks come from its GT disparity and image gradient).
The validation scenes that chose the shipped θ (seed 500) are neither these nor the training scenes.

``python -m bench.ablation`` prints a markdown table and the JSON of the flat keys ``ablation_<data>_<model>_<metric>``
(``abs_rel``, ``within_1pct``, ``within_2pct``, ``median_ae``, and ``abs_rel`` per region); ``run()`` returns the
dict. ``RAMVSNET_WEIGHTS_DIR`` selects other weights (ramvsnet/inference/bundled.py). Takes a few minutes on 2 cores.
"""

from __future__ import annotations

import json
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

SCENES, VIEWS, SEED = 3, 10, 1000
#: (row name, model, extra infer options): the shipped RA-MVSNet (θ from its card), the same weights at the
#: paper's θ = 0.1, and the baseline.
VARIANTS = (("ramvsnet", "ramvsnet", []), ("ramvsnet_theta0.1", "ramvsnet", ["--theta", "0.1"]),
            ("casmvsnet", "casmvsnet", []))
REGIONS = ("boundary", "textureless", "other")


def _cli(argv: list[str]) -> None:
    from ramvsnet.cli import main

    if main(argv) != 0:
        raise RuntimeError(f"ramvsnet {' '.join(argv)} failed")


def _scene_metrics(scenes: list[Path], runs: list[Path]) -> dict[str, dict]:
    """Depth metrics pooled over every view of every (scene, run) pair, overall and per region."""
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.evaluation.depth_metrics import depth_metrics
    from ramvsnet.inference.run_folder import RunFolder

    preds, gts, masks = [], [], {name: [] for name in REGIONS}
    for scene_root, run_root in zip(scenes, runs):
        scene = load_scene_folder(scene_root)
        run = RunFolder.open(run_root)
        for view in run.info().view_ids:
            gt = scene.views[view].load_depth()
            pred = run.read_depth(view)
            boundary = scene.views[view].load_boundary()
            textureless = scene.views[view].load_textureless()
            preds.append(pred.ravel())
            gts.append(gt.ravel())
            masks["boundary"].append(boundary.ravel())
            masks["textureless"].append(textureless.ravel())
            masks["other"].append((~boundary & ~textureless).ravel())
    pred, gt = np.concatenate(preds), np.concatenate(gts)
    out = {"all": asdict(depth_metrics(pred, gt))}
    for name in REGIONS:
        out[name] = asdict(depth_metrics(pred, gt, np.concatenate(masks[name])))
    return out


def _evaluate(name: str, scenes: list[Path], work: Path, views: int, extra: list[str]) -> dict[str, dict]:
    results = {}
    for row, model, options in VARIANTS:
        runs = []
        for scene in scenes:
            out = work / f"{name}_{row}_{scene.name}"
            _cli(["infer", str(scene), "--out", str(out), "--model", model, "--views", str(views), "--quiet",
                  "--overwrite", *options, *extra])
            runs.append(out)
        results[row] = _scene_metrics(scenes, runs)
    return results


def _table(name: str, results: dict[str, dict]) -> str:
    rows = [f"| {name} | model | AbsRel | <1 % | <2 % | median AE | AbsRel boundary | AbsRel textureless | "
            "AbsRel other |", "|---|---|---|---|---|---|---|---|---|"]
    for model, m in results.items():
        a = m["all"]
        rows.append(f"| | {model} | {a['abs_rel']:.4f} | {a['within_1pct']:.3f} | {a['within_2pct']:.3f} | "
                    f"{a['median_ae']:.2f} | " + " | ".join(f"{m[r]['abs_rel']:.4f}" for r in REGIONS) + " |")
    return "\n".join(rows)


def _flat(name: str, results: dict[str, dict]) -> dict[str, float]:
    flat = {}
    for model, m in results.items():
        for key in ("abs_rel", "within_1pct", "within_2pct", "median_ae"):
            flat[f"ablation_{name}_{model}_{key}"] = m["all"][key]
        for region in REGIONS:
            flat[f"ablation_{name}_{model}_abs_rel_{region}"] = m[region]["abs_rel"]
    return flat


def run() -> dict[str, float]:
    import torch

    torch.manual_seed(0)
    flat: dict[str, float] = {}
    tables = []
    with tempfile.TemporaryDirectory(prefix="ramvsnet-ablation-") as tmp:
        work = Path(tmp)
        for height, width in ((128, 160), (256, 320)):
            root = work / f"synth_{height}x{width}"
            _cli(["synth", str(root), "--scenes", str(SCENES), "--views", str(VIEWS), "--height", str(height),
                  "--width", str(width), "--seed", str(SEED), "--lightings", "1", "--no-progress"])
            scenes = sorted(p for p in root.iterdir() if p.is_dir())
            name = f"synthetic_{height}x{width}"
            results = _evaluate(name, scenes, work, 5, [])
            tables.append(_table(name, results))
            flat.update(_flat(name, results))
        moto = work / "motorcycle"
        _cli(["sample", "motorcycle", str(moto)])
        results = _evaluate("motorcycle", [moto], work, 2, [])
        tables.append(_table("motorcycle", results))
        flat.update(_flat("motorcycle", results))
    print("\n\n".join(tables), file=sys.stderr)
    return flat


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
