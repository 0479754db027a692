"""Stage-1 plane counts on DTU's geometry at DTU's sizes: the default rule against the trained count (issue 11.1).

The default N₁ of ``infer`` (``ramvsnet/inference/planes.py``) keeps the stage-1 epipolar step the weights were
trained at, so it grows with the image size and the depth range. The ablation's data hardly exercise it: at
256×320 and on the motorcycle pair the rule asks for 64–75 planes against the trained 64. This benchmark renders
the rig whose geometry is DTU's (``ramvsnet synth --rig dtu --realistic``: cameras on a spherical cap, depths about
425–935 mm) at the sizes DTU is run at, and scores both shipped models at the trained N₁ and at the rule's, N₂ and
N₃ as trained, N = 5 views:

- 512×640: :data:`SCENES_512` scenes of :data:`VIEWS_512` views, seed 9100, every view a reference;
- 864×1152 (the paper's DTU test size): :data:`SCENES_864` scenes of :data:`VIEWS_864` views, seed 9200,
  :data:`REFERENCES_864` reference views per scene (spread over the views).

Seeds 9100 and 9200 are neither training (0–4200) nor validation (500) nor ablation (1000) seeds.

Keys, per size ``<H>x<W>``: ``planes_dtu_<size>_rule_n1`` (the rule's N₁, median over the scenes), and per model
and plane choice (``trained``, ``rule``) ``planes_dtu_<size>_<model>_<choice>_<metric>`` with the metrics
``abs_rel``, ``median_ae`` (mm), ``within_1pct`` (pooled over all GT pixels of the references), the AbsRel and
median error over the pixels hidden from at least one of their source views and over the rest (``_occluded``,
``_unoccluded``; :mod:`ramvsnet.evaluation.visibility`) with their share ``occluded_share``, and
``forward_s_per_view`` (the network alone, from run.json, an inner figure). ``python -m bench.plane_counts``
prints the JSON; about 15 minutes on 2 cores.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ramvsnet.data.scene_folder import SceneFolder

MODELS = ("ramvsnet", "casmvsnet")
SCENES_512, VIEWS_512 = 3, 10
SCENES_864, VIEWS_864, REFERENCES_864 = 2, 8, 4
NUM_VIEWS = 5


@dataclass(frozen=True)
class SizeSet:
    """One size of the benchmark: ``scenes`` scenes of ``views`` views at ``height``×``width`` from ``seed``;
    ``references`` reference views per scene, or None for all."""

    height: int
    width: int
    scenes: int
    views: int
    seed: int
    references: int | None = None

    @property
    def name(self) -> str:
        return f"{self.height}x{self.width}"


SIZES = (SizeSet(512, 640, SCENES_512, VIEWS_512, 9100),
         SizeSet(864, 1152, SCENES_864, VIEWS_864, 9200, REFERENCES_864))


def spread_references(view_ids: Sequence[int], count: int | None) -> tuple[int, ...] | None:
    """``count`` view ids spread evenly over ``view_ids`` (every ⌊n / count⌋-th from the first), or None (all)."""
    if count is None or count >= len(view_ids):
        return None
    step = max(1, len(view_ids) // count)
    return tuple(view_ids[::step][:count])


def trained_planes(model: str) -> tuple[int, int, int]:
    """The bundled ``model`` weights' own plane counts."""
    from ramvsnet.inference.bundled import bundled_weights
    from ramvsnet.models.weights import read_config

    n1, n2, n3 = (int(n) for n in read_config(bundled_weights(model)).num_hypotheses)
    return n1, n2, n3


def rule_planes(scene: Path | SceneFolder, model: str) -> tuple[int, int, int]:
    """The plane counts ``infer`` chooses by default for ``scene`` (a scene folder's root, or one already loaded)
    with the bundled ``model`` weights."""
    from ramvsnet.data.scene_folder import SceneFolder, load_scene_folder
    from ramvsnet.inference.bundled import bundled_weights
    from ramvsnet.inference.planes import default_planes, scene_epipolar_lengths
    from ramvsnet.models.weights import read_card

    card = read_card(bundled_weights(model))
    loaded = scene if isinstance(scene, SceneFolder) else load_scene_folder(scene)
    return default_planes(trained_planes(model), card, scene_epipolar_lengths(loaded))


def score(scenes: Sequence[Path], model: str, planes: tuple[int, int, int] | None, references: int | None,
          work: Path) -> dict[str, float]:
    """Runs ``model`` on ``scenes`` with ``planes`` (None: the default rule) and pools the depth metrics."""
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.evaluation.run_depth import run_depth_metrics
    from ramvsnet.evaluation.visibility import visibility_depth_metrics
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.pipeline import InferConfig, infer

    pairs, forward_s, views = [], 0.0, 0
    for root in scenes:
        scene = load_scene_folder(root)
        out = work / f"{model}_{'rule' if planes is None else 'x'.join(map(str, planes))}_{root.name}"
        result = infer(root, out, InferConfig(model=model, num_views=NUM_VIEWS, planes=planes, overwrite=True,
                                              progress=False,
                                              views=spread_references(scene.view_ids, references)))
        forward_s += result.info.timings_s["forward_s"]
        views += len(result.info.view_ids)
        pairs.append((RunFolder.open(out), scene))
    metrics = run_depth_metrics(pairs)
    visibility = visibility_depth_metrics(pairs)
    if metrics is None or visibility is None:
        raise RuntimeError("the rendered scenes have no GT depth")
    pooled = metrics.as_dict()["all"]
    return {"abs_rel": pooled["abs_rel"], "median_ae": pooled["median_ae"], "within_1pct": pooled["within_1pct"],
            "abs_rel_occluded": visibility.occluded.abs_rel, "abs_rel_unoccluded": visibility.unoccluded.abs_rel,
            "median_ae_occluded": visibility.occluded.median_ae,
            "median_ae_unoccluded": visibility.unoccluded.median_ae, "occluded_share": visibility.occluded_share,
            "forward_s_per_view": forward_s / max(1, views)}


def render_size(root: Path, size: SizeSet) -> list[Path]:
    """The scene folders of ``size`` (DTU's rig, ``--realistic``) under ``root``, rendered unless a previous call
    wrote them all."""
    from ramvsnet.synth.config import SynthConfig
    from ramvsnet.synth.scene_writer import generate_scenes_once

    config = SynthConfig(views=size.views, height=size.height, width=size.width, seed=size.seed,
                         lightings=1, rig="dtu", photometric=True, shadows=True)
    return generate_scenes_once(root, config, size.scenes)


def run(sizes: Sequence[SizeSet] = SIZES, models: Sequence[str] = MODELS) -> dict[str, float]:
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="ramvsnet-plane-counts-") as tmp:
        work = Path(tmp)
        for size in sizes:
            scenes = render_size(work / f"scenes_{size.name}", size)
            prefix = f"planes_dtu_{size.name}"
            for model in models:
                rules = [rule_planes(root, model) for root in scenes]
                if model == models[0]:
                    out[f"{prefix}_rule_n1"] = float(statistics.median(r[0] for r in rules))
                trained = trained_planes(model)
                for choice, planes in (("trained", trained), ("rule", None)):
                    figures = score(scenes, model, planes, size.references, work / size.name)
                    for key, value in figures.items():
                        out[f"{prefix}_{model}_{choice}_{key}"] = value
    return out


def main() -> int:
    print(json.dumps(run(), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
