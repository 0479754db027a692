"""RA-MVSNet against the CasMVSNet baseline on data never seen in training (issue 4's ablation).

Held-out synthetic scenes: ``ramvsnet synth`` with seed 1000 (the shipped weights were trained on seed 0, 100 and
200 scenes), ``SCENES`` scenes of ``VIEWS`` views at 128×160 and at 256×320 with the default (clean) renderer and
DTU-like rig, and at 256×320 capture-like (``--realistic --rig dtu-varied``, row ``realistic_256x320``); a
hand-held capture rendered, exported as a COLMAP model with noisy SfM points and imported with ``ramvsnet import
colmap`` (``bench/colmap_capture.py``), scored against its SfM points like a real capture without GT (row
``colmap_capture``: AbsRel, median relative error, share within 1 %), and two such captures at 512×640 pooled
(row ``colmap_capture_512x640``, the two bundled models only: a capture's size, where they differ from
256×320's); and the real Middlebury motorcycle pair
(``ramvsnet sample motorcycle``; 2 views, 500×741, depths 2.1–5.0 m, disparities up to 62 px), at full size and at
half size (``--max-size 370``, 250×370, which brings its disparities into the range the zoom-augmented training
covers; GT is resized to the prediction by nearest neighbour). Both models run with their bundled weights, N = 5
views (2 on the motorcycle), θ and fused stages as in their config, plus RA-MVSNet at the paper's θ = 0.1 (row
``ramvsnet_theta0.1``), with Algorithm 1's dropping (``_drop``: errors over predicted pixels, plus coverage) and with
the guarded rule (``_guard``, ε = 1 %), and both models at their trained 64/32/8 planes instead of the default plane
count (``_planes_trained``, where the two differ); depth metrics over all GT pixels and per region
(boundary, textureless, other; the motorcycle's masks come from its GT disparity and image gradient), and where the
source views have GT depth too (every set but the COLMAP capture; the motorcycle's right view has the left disparity
forward-warped) over the pixels hidden from at least one of their source views (``abs_rel_occluded``,
:mod:`ramvsnet.evaluation.visibility`) and the rest (``abs_rel_unoccluded``), with ``ablation_<data>_occluded_share``.
The validation scenes that chose the shipped θ (seed 500) are neither these nor the training scenes.

``python -m bench.ablation`` prints a markdown table and the JSON of the flat keys ``ablation_<data>_<model>_<metric>``
(``abs_rel``, ``within_1pct``, ``within_2pct``, ``median_ae``, and ``abs_rel`` per region), plus
``ablation_<data>_boundary_views_ra_better`` / ``_compared``: on how many views, compared one by one, the shipped
RA-MVSNet's boundary AbsRel is below the baseline's; ``run()`` returns the dict. ``RAMVSNET_WEIGHTS_DIR`` selects
other weights (ramvsnet/inference/bundled.py). Takes a few minutes on 2 cores.
"""

from __future__ import annotations

import json
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ramvsnet.evaluation.run_depth import REGIONS
from ramvsnet.pipeline import InferConfig, infer
from ramvsnet.samples.motorcycle import write_motorcycle_scene
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import generate_scenes_once, is_scene_folder

SCENES, VIEWS, SEED = 6, 10, 1000
#: ``ramvsnet synth --realistic --rig dtu-varied`` (realistic = photometric + shadows).
REALISTIC = {"photometric": True, "shadows": True, "rig": "dtu-varied"}
#: (row name, model, InferConfig fields): the shipped RA-MVSNet (θ and fused stages from its config), the same
#: weights at the paper's θ = 0.1 and at θ = 1 (no plane dropped: the paper's "two-branch, no fusion" row), and the
#: baseline.
VARIANTS = (("ramvsnet", "ramvsnet", {}), ("ramvsnet_theta0.1", "ramvsnet", {"theta": 0.1}),
            ("ramvsnet_theta0.1_drop", "ramvsnet", {"theta": 0.1, "fusion_fallback": "drop"}),
            ("ramvsnet_theta0.1_guard", "ramvsnet", {"theta": 0.1, "min_kept_mass": 0.01}),
            ("casmvsnet", "casmvsnet", {}),
            ("ramvsnet_planes_trained", "ramvsnet", {"planes": (64, 32, 8)}),
            ("casmvsnet_planes_trained", "casmvsnet", {"planes": (64, 32, 8)}))
#: Rows run only where the default plane count differs from the trained one (larger disparity ranges).
ONLY_ON = {"ramvsnet_planes_trained": ("motorcycle", "motorcycle_half", "colmap_capture"),
           "casmvsnet_planes_trained": ("motorcycle", "motorcycle_half", "colmap_capture")}
#: Rows measured on the main data sets only (left out at 128×160, where they add minutes and little information).
SECONDARY = ("ramvsnet_theta0.1_drop", "ramvsnet_theta0.1_guard")
SKIP_SECONDARY = ("synthetic_128x160",)
#: The visibility split reported besides the regions, where the scenes have GT depth in every view.
VISIBILITY = ("occluded", "unoccluded")
#: Rows whose depth maps are filtered (dropped pixels have no depth): errors over predicted pixels, plus coverage.
FILTERED = ("ramvsnet_theta0.1_drop",)


def _scene_metrics(scenes: list[Path], runs: list[Path], predicted_only: bool = False) -> dict[str, dict]:
    """Depth metrics pooled over every view of every (scene, run) pair, overall and per region; where the scenes have
    GT depth in the source views, also over the pixels some source view cannot see (``occluded``, with its
    ``occluded_share``) and the rest (``unoccluded``; :mod:`ramvsnet.evaluation.visibility`)."""
    from dataclasses import asdict

    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.evaluation.run_depth import run_depth_metrics
    from ramvsnet.evaluation.visibility import visibility_depth_metrics
    from ramvsnet.inference.run_folder import RunFolder

    pairs = [(RunFolder.open(r), load_scene_folder(s)) for s, r in zip(scenes, runs)]
    out: dict[str, Any] = run_depth_metrics(pairs, predicted_only=predicted_only).as_dict()
    visibility = visibility_depth_metrics(pairs)
    if visibility is not None and not predicted_only:
        out["occluded"], out["unoccluded"] = asdict(visibility.occluded), asdict(visibility.unoccluded)
        out["occluded_share"] = visibility.occluded_share
    return out


def _boundary_wins(scenes: list[Path], runs_a: list[Path], runs_b: list[Path]) -> tuple[int, int]:
    """(views where run A's boundary AbsRel is below run B's, views compared): a paired view-by-view count, to tell a
    pooled difference from the noise of a few scenes."""
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.evaluation.run_depth import run_depth_metrics
    from ramvsnet.inference.run_folder import RunFolder

    wins = total = 0
    for scene_root, a_root, b_root in zip(scenes, runs_a, runs_b):
        scene, a, b = load_scene_folder(scene_root), RunFolder.open(a_root), RunFolder.open(b_root)
        for view in a.info().view_ids:
            ma, mb = run_depth_metrics([(a, scene)], [view]), run_depth_metrics([(b, scene)], [view])
            if ma is None or mb is None or ma.boundary is None or not ma.boundary.pixels:
                continue
            wins += int(ma.boundary.abs_rel < mb.boundary.abs_rel)
            total += 1
    return wins, total


def infer_scenes(scenes: list[Path] | tuple[Path, ...], work: Path, prefix: str, **options: Any) -> list[Path]:
    """``infer`` on each scene into ``work/{prefix}_{scene name}`` (``{prefix}_{index}_{scene name}`` when two
    scenes share a name; replaced if there), InferConfig ``options`` besides; returns the run folders in scene
    order."""
    names = [scene.name for scene in scenes]
    repeated = len(set(names)) < len(names)
    runs = []
    for index, scene in enumerate(scenes):
        out = work / (f"{prefix}_{index}_{scene.name}" if repeated else f"{prefix}_{scene.name}")
        infer(scene, out, InferConfig(overwrite=True, progress=False, **options))
        runs.append(out)
    return runs


def _evaluate(name: str, scenes: list[Path], work: Path, views: int, extra: dict) -> dict[str, dict]:
    results, runs = {}, {}
    for row, model, options in VARIANTS:
        if (row in SECONDARY and name in SKIP_SECONDARY) or (row in ONLY_ON and name not in ONLY_ON[row]):
            continue
        runs[row] = infer_scenes(scenes, work, f"{name}_{row}", model=model, num_views=views, **options, **extra)
        results[row] = _scene_metrics(scenes, runs[row], predicted_only=row in FILTERED)
    wins, total = _boundary_wins(scenes, runs["ramvsnet"], runs["casmvsnet"])
    results["ramvsnet"]["boundary_views"] = {"ra_better": wins, "compared": total}
    return results


def _table(name: str, results: dict[str, dict]) -> str:
    rows = [f"| {name} | model | AbsRel | <1 % | <2 % | median AE | coverage | AbsRel boundary | AbsRel textureless | "
            "AbsRel other | coverage boundary | AbsRel occluded | AbsRel unoccluded |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for model, m in results.items():
        a = m["all"]
        rows.append(f"| | {model} | {a['abs_rel']:.4f} | {a['within_1pct']:.3f} | {a['within_2pct']:.3f} | "
                    f"{a['median_ae']:.2f} | {a['coverage']:.3f} | "
                    + " | ".join(f"{m[r]['abs_rel']:.4f}" for r in REGIONS) + f" | {m['boundary']['coverage']:.3f} | "
                    + " | ".join(f"{m[r]['abs_rel']:.4f}" if r in m else "–" for r in VISIBILITY) + " |")
    views = results["ramvsnet"]["boundary_views"]
    rows.append(f"ramvsnet's boundary AbsRel below casmvsnet's on {views['ra_better']} of {views['compared']} views")
    if "occluded_share" in results["ramvsnet"]:
        rows.append(f"occluded: {results['ramvsnet']['occluded_share']:.1%} of the GT pixels are hidden from at least "
                    "one of their source views")
    return "\n".join(rows)


def _flat(name: str, results: dict[str, dict]) -> dict[str, float]:
    flat = {}
    for model, m in results.items():
        for key in ("abs_rel", "within_1pct", "within_2pct", "median_ae", "coverage"):
            flat[f"ablation_{name}_{model}_{key}"] = m["all"][key]
        for region in REGIONS:
            flat[f"ablation_{name}_{model}_abs_rel_{region}"] = m[region]["abs_rel"]
            if model in FILTERED:
                flat[f"ablation_{name}_{model}_coverage_{region}"] = m[region]["coverage"]
        for region in VISIBILITY:
            if region in m:
                flat[f"ablation_{name}_{model}_abs_rel_{region}"] = m[region]["abs_rel"]
    views = results["ramvsnet"]["boundary_views"]
    flat[f"ablation_{name}_boundary_views_ra_better"] = views["ra_better"]
    flat[f"ablation_{name}_boundary_views_compared"] = views["compared"]
    if "occluded_share" in results["ramvsnet"]:
        flat[f"ablation_{name}_occluded_share"] = results["ramvsnet"]["occluded_share"]
    return flat


def _colmap_capture(work: Path) -> tuple[str, dict[str, float]]:
    """The COLMAP-capture row: every variant scored against the capture's SfM points."""
    from bench.colmap_capture import capture_scene, sfm_scores

    scene = capture_scene(work / "capture")
    rows = ["| colmap_capture | model | AbsRel (SfM) | median rel | <1 % |", "|---|---|---|---|---|"]
    flat: dict[str, float] = {}
    for row, model, options in VARIANTS:
        if row in ONLY_ON and "colmap_capture" not in ONLY_ON[row]:
            continue
        out = work / f"capture_{row}"
        infer(scene, out, InferConfig(model=model, num_views=5, overwrite=True, progress=False, **options))
        scores = sfm_scores(out, scene)
        rows.append(f"| | {row} | {scores['abs_rel']:.4f} | {scores['median_rel']:.4f} | "
                    f"{scores['within_1pct']:.3f} |")
        for key in ("abs_rel", "median_rel", "within_1pct"):
            flat[f"ablation_colmap_capture_{row}_{key}"] = float(scores[key])
    return "\n".join(rows), flat


def _colmap_captures_large(work: Path) -> tuple[str, dict[str, float]]:
    """The 512×640 captures' row: each bundled model, pooled over the captures' SfM points."""
    from bench.colmap_capture import LARGE_SEEDS, LARGE_SIZE, capture_scenes, pooled_sfm_scores

    name = f"colmap_capture_{LARGE_SIZE[0]}x{LARGE_SIZE[1]}"
    scenes = capture_scenes(work / name, LARGE_SIZE, LARGE_SEEDS)
    rows = [f"| {name} | model | AbsRel (SfM) | median rel | <1 % |", "|---|---|---|---|---|"]
    flat: dict[str, float] = {}
    for model in ("ramvsnet", "casmvsnet"):
        runs = infer_scenes(scenes, work, f"{name}_{model}", model=model, num_views=5)
        scores = pooled_sfm_scores(zip(runs, scenes, strict=True))
        rows.append(f"| | {model} | {scores['abs_rel']:.4f} | {scores['median_rel']:.4f} | "
                    f"{scores['within_1pct']:.3f} |")
        for key in ("abs_rel", "median_rel", "within_1pct"):
            flat[f"ablation_{name}_{model}_{key}"] = float(scores[key])
    return "\n".join(rows), flat


@dataclass(frozen=True)
class HeldOutSet:
    """One held-out data set: its scene folders, the views per forward N, InferConfig fields, and how it is scored."""

    scenes: tuple[Path, ...]
    views: int
    extra: dict[str, Any] = field(default_factory=dict)
    #: scored against the scenes' SfM points (``bench.colmap_capture.sfm_scores``) instead of their GT depth
    sfm: bool = False


#: The held-out sets with depth GT, in the order they are run and printed.
HELD_OUT_SETS = ("synthetic_128x160", "synthetic_256x320", "realistic_256x320", "motorcycle", "motorcycle_half")


def held_out_sets(work: Path, names: tuple[str, ...] = HELD_OUT_SETS) -> dict[str, HeldOutSet]:
    """The named held-out sets, their scenes written under ``work`` (kept where a previous call wrote them)."""
    sets: dict[str, HeldOutSet] = {}
    for kind, height, width, switches in (("synthetic", 128, 160, {}), ("synthetic", 256, 320, {}),
                                           ("realistic", 256, 320, REALISTIC)):
        name = f"{kind}_{height}x{width}"
        if name not in names:
            continue
        config = SynthConfig(views=VIEWS, height=height, width=width, seed=SEED, lightings=1, **switches)
        sets[name] = HeldOutSet(tuple(generate_scenes_once(work / name, config, SCENES)), 5)
    if "motorcycle" in names or "motorcycle_half" in names:
        moto = work / "motorcycle"
        if not is_scene_folder(moto):
            write_motorcycle_scene(moto, overwrite=True)
        for name, extra in (("motorcycle", {}), ("motorcycle_half", {"max_size": 370})):
            if name in names:
                sets[name] = HeldOutSet((moto,), 2, extra)
    return {name: sets[name] for name in names}


def run() -> dict[str, float]:
    import torch

    torch.manual_seed(0)
    flat: dict[str, float] = {}
    tables = []
    with tempfile.TemporaryDirectory(prefix="ramvsnet-ablation-") as tmp:
        work = Path(tmp)
        for name, held_out in held_out_sets(work).items():
            results = _evaluate(name, list(held_out.scenes), work, held_out.views, held_out.extra)
            tables.append(_table(name, results))
            flat.update(_flat(name, results))
        capture, capture_rows = _colmap_capture(work)
        tables.append(capture)
        flat.update(capture_rows)
        large, large_rows = _colmap_captures_large(work)
        tables.append(large)
        flat.update(large_rows)
    print("\n\n".join(tables), file=sys.stderr)
    return flat


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
