"""Choosing RA-MVSNet's fusion settings (θ and the fused stages) for a trained model, on validation scenes.

The paper fixes θ = 0.1 for DTU-trained weights; a short CPU training leaves the distance branch less accurate, and
the best θ then differs. This picks, for one weights file, the ``(fusion_stages, θ)`` of a small grid with the lowest
mean AbsRel on validation scenes that are neither training nor test scenes: ``ramvsnet synth`` with seed
:data:`VALIDATION_SEED`, :data:`SCENES` scenes of :data:`VIEWS` views at each of :data:`SIZES` (two scales, so that
the choice does not favour the training resolution) with :data:`SYNTH_SWITCHES` (the capture-like photometry and
rig the shipped weights train on), N = 5. θ = 1 keeps every plane, so both stage settings equal the plain
expectation there and it is run once.

The θ grid and τ are chosen together (``ModelConfig.sdf_scale_planes``, τ = 10 plane spacings): a stage whose
window spans ±w spacings around its centre has |S*| ≤ tanh(w / τ), so any θ above that keeps every plane of the
stage. Stage 3 (8 planes, ±3.5 spacings) keeps everything from θ ≈ 0.34, stage 2 (32 planes at twice the base
interval, ±15.5 of its spacings) from θ ≈ 0.91; the grid is therefore dense below 0.35, where θ changes what the
last stage keeps, and the viewer's slider spans the same (0, 1].

``python -m ramvsnet.training.theta_selection WEIGHTS [--write OUT.safetensors]`` prints the sweep as JSON; with
``--write`` it saves the weights with the chosen settings in their config and the sweep under ``theta_selection``
in the card, plus the card as ``OUT.json`` next to them (both atomically). A few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

__all__ = ["FusionChoice", "GRID", "choose", "pooled_abs_rel", "require_distance_branch", "sweep", "write_choice"]

VALIDATION_SEED = 500
SCENES, VIEWS = 3, 10
SIZES = ((128, 160), (256, 320))
THETAS = (0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0)
#: The validation scenes' realism switches (``ramvsnet synth --realistic --rig dtu-varied``).
SYNTH_SWITCHES = ("--realistic", "--rig", "dtu-varied")
_SYNTH_FIELDS = {"photometric": True, "shadows": True, "rig": "dtu-varied"}
STAGES = ("all", "last")


@dataclass(frozen=True)
class FusionChoice:
    """One grid point: which stages fuse and the threshold θ on |S|."""

    fusion_stages: str
    theta: float

    @property
    def key(self) -> str:
        return f"{self.fusion_stages}/theta={self.theta:g}"


#: The grid, θ = 1 once (every plane kept: both stage settings give the expectation), as "last" (the default
#: fusion_stages, under which the viewer's θ re-fusion is exact).
GRID = tuple(FusionChoice(stages, theta) for stages in STAGES for theta in THETAS
             if not (theta == 1.0 and stages == "all"))


def pooled_abs_rel(scenes: list[Path], runs: list[Path]) -> dict[str, float]:
    """AbsRel and median absolute error pooled over every view of every (scene, run) pair, plus boundary AbsRel."""
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.evaluation.run_depth import run_depth_metrics
    from ramvsnet.inference.run_folder import RunFolder

    metrics = run_depth_metrics([(RunFolder.open(r), load_scene_folder(s)) for s, r in zip(scenes, runs)])
    boundary = metrics.boundary.abs_rel if metrics.boundary is not None else float("nan")
    return {"abs_rel": round(metrics.all.abs_rel, 5), "median_ae": round(metrics.all.median_ae, 4),
            "abs_rel_boundary": round(boundary, 5)}


def validation_scenes(work: Path) -> dict[str, list[Path]]:
    """Writes the validation scenes under ``work``; {"HxW": scene folders}."""
    from ramvsnet.synth.config import SynthConfig
    from ramvsnet.synth.scene_writer import generate_scenes

    out = {}
    for height, width in SIZES:
        root = work / f"validation_{height}x{width}"
        config = SynthConfig(views=VIEWS, height=height, width=width, lightings=1, seed=VALIDATION_SEED,
                             **_SYNTH_FIELDS)
        out[f"{height}x{width}"] = sorted(generate_scenes(root, config, SCENES))
    return out


def sweep(weights: Path, scenes: dict[str, list[Path]], work: Path) -> dict[str, dict[str, dict[str, float]]]:
    """{choice key: {"HxW": metrics, "mean_abs_rel": {...}}} for every grid point."""
    from ramvsnet.pipeline import InferConfig, infer

    results: dict[str, dict[str, dict[str, float]]] = {}
    for choice in GRID:
        row: dict[str, dict[str, float]] = {}
        for size, folders in scenes.items():
            runs = []
            for folder in folders:
                out = work / f"run_{choice.fusion_stages}_{choice.theta:g}_{size}_{folder.name}"
                infer(folder, out, InferConfig(weights=weights, num_views=5, theta=choice.theta,
                                               fusion_stages=choice.fusion_stages, overwrite=True, progress=False))
                runs.append(out)
            row[size] = pooled_abs_rel(folders, runs)
        row["mean"] = {"abs_rel": round(float(np.mean([row[s]["abs_rel"] for s in scenes])), 5)}
        results[choice.key] = row
    return results


def choose(results: dict[str, dict[str, dict[str, float]]]) -> FusionChoice:
    """The grid point with the lowest mean AbsRel over the validation scales (the first one on a tie)."""
    return min(GRID, key=lambda c: results[c.key]["mean"]["abs_rel"])


def write_choice(weights: Path, out: Path, choice: FusionChoice,
                 results: dict[str, dict[str, dict[str, float]]]) -> Path:
    """Saves ``weights`` as ``out`` with ``choice`` in the config and the sweep in the card (and ``out.json``)."""
    from ramvsnet.models.weights import load_model, read_card, save_weights_and_card

    model = load_model(weights)
    model.config = replace(model.config, theta=choice.theta, fusion_stages=choice.fusion_stages)
    card = read_card(weights)
    card["theta_selection"] = {
        "chosen": asdict(choice),
        "how": (f"python -m ramvsnet.training.theta_selection: grid {[c.key for c in GRID]} on validation scenes "
                f"never used for training or testing (ramvsnet synth --scenes {SCENES} --views {VIEWS} --seed "
                f"{VALIDATION_SEED} --lightings 1 {' '.join(SYNTH_SWITCHES)} at "
                f"{', '.join(f'{h}x{w}' for h, w in SIZES)}), N = 5, lowest "
                "mean AbsRel over the scales"),
        "validation": results,
    }
    return save_weights_and_card(model, out, card)


def require_distance_branch(weights: Path, what: str) -> None:
    """Raises :class:`~ramvsnet.errors.InputError` naming ``weights`` unless it has a distance branch; ``what`` ends
    the message ("there is no θ to choose")."""
    from ramvsnet.errors import InputError
    from ramvsnet.models.weights import read_config

    if not read_config(weights).distance_branch:
        raise InputError(weights, "config", f"has no distance branch; {what}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ramvsnet.training.theta_selection", description=__doc__)
    parser.add_argument("weights", type=Path, help="RA-MVSNet weights (.safetensors)")
    parser.add_argument("--write", type=Path, metavar="OUT.safetensors",
                        help="save the weights with the chosen settings (may equal WEIGHTS)")
    args = parser.parse_args(argv)
    from ramvsnet.errors import InputError

    try:
        require_distance_branch(args.weights, "there is no θ to choose")
        with tempfile.TemporaryDirectory(prefix="ramvsnet-theta-") as tmp:
            work = Path(tmp)
            results = sweep(args.weights, validation_scenes(work), work)
            choice = choose(results)
            if args.write is not None:
                write_choice(args.weights, args.write, choice, results)
    except InputError as error:
        print(f"theta_selection: error: {error}", file=sys.stderr)
        return 2
    print(json.dumps({"chosen": asdict(choice), "validation": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
