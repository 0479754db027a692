"""Per-switch ablation of the synthetic generator (issue 11.2): what each realism switch of ``ramvsnet synth`` does
to a fine-tune, scored on the motorcycle pair, the rendered COLMAP capture and the θ-selection validation scenes.

Every variant fine-tunes the same start (the bundled RA-MVSNet weights unless ``--init``) for :data:`STEPS` steps
with the same seed, schedule and scene seed; only the data differ, by one switch (:data:`VARIANTS`):

* ``plain``: ``--rig dtu-varied`` and nothing else (the default renderer: photographs as textures, no camera
  effects, Lambertian-plus-Phong shading without shadows);
* ``photometric``: + per-view exposure, white balance, noise, vignetting, defocus, JPEG;
* ``shadows``: + cast shadows, ambient occlusion, glossy materials;
* ``clutter``: + a table in a room with background objects;
* ``realistic``: + photometric and shadows (the shipped weights' data);
* ``stereo`` / ``orbit``: the plain renderer on the Middlebury-like and the hand-held rig instead of dtu-varied.

Scenes: :data:`SCENES` × :data:`VIEWS` at 256×320 (stereo: as many 9-view scenes as give the same item count),
seed :data:`SCENE_SEED` for all, so the objects and textures are drawn alike. Training: ``synthetic-cpu`` crops,
64/32/8 planes, lr 2e-4 after 20 warm-up steps, distance term on, ``--set seed=3``; one thread per run. Scoring
(θ = 0.3 at the last stage for every row, the shipped setting, so rows differ by their weights only): the
θ-selection validation scenes (``ramvsnet.training.theta_selection``: seed 500, 3 scenes × 10 views at 128×160
and 256×320, ``--realistic --rig dtu-varied``, mean AbsRel), the motorcycle pair at full and half size, and the
COLMAP capture against its SfM points (``bench/colmap_capture.py``). The row ``start`` scores the start weights.
A second seed of ``plain`` (``plain_seed4``) shows the run-to-run noise of such a fine-tune.

``python -m bench.synth_switches train --work DIR`` renders and trains what is missing (two runs at a time;
resumable); ``python -m bench.synth_switches eval --work DIR`` prints a markdown table and the JSON of
``switches_<data>_<variant>_<metric>`` keys.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

STEPS = 120
SCENES, VIEWS, SCENE_SEED = 10, 12, 3000
#: (variant, synth switches, training seed).
VARIANTS: tuple[tuple[str, tuple[str, ...], int], ...] = (
    ("plain", ("--rig", "dtu-varied"), 3),
    ("photometric", ("--rig", "dtu-varied", "--photometric"), 3),
    ("shadows", ("--rig", "dtu-varied", "--shadows"), 3),
    ("clutter", ("--rig", "dtu-varied", "--clutter"), 3),
    ("realistic", ("--rig", "dtu-varied", "--realistic"), 3),
    ("stereo", ("--rig", "stereo"), 3),
    ("orbit", ("--rig", "orbit"), 3),
    ("plain_seed4", ("--rig", "dtu-varied"), 4),
)
#: The fusion setting every row is scored at (the shipped weights' choice).
THETA, FUSION_STAGES = 0.3, "last"


def data_folder(work: Path, switches: tuple[str, ...]) -> Path:
    """The rendered scenes of one switch set (shared by variants that differ only in their seed)."""
    return work / "data" / "_".join(s.lstrip("-") for s in switches)


def synth_command(work: Path, switches: tuple[str, ...]) -> list[str]:
    """The ``ramvsnet synth`` command of one variant's data."""
    stereo = "stereo" in switches
    views = 9 if stereo else VIEWS
    scenes = -(-SCENES * VIEWS // views)  # the same item count on the 9-view rig
    return ["ramvsnet", "synth", str(data_folder(work, switches)), "--scenes", str(scenes), "--views", str(views),
            "--height", "256", "--width", "320", "--seed", str(SCENE_SEED), "--lightings", "1", *switches, "--quiet"]


def train_command(name: str, seed: int, data: Path, work: Path, init: Path) -> list[str]:
    """The ``ramvsnet train`` command of one variant (resumes from its checkpoint when there is one)."""
    out = work / name
    if (out / "checkpoint.safetensors").exists():
        return ["ramvsnet", "train", "--data", str(data), "--out", str(out), "--resume", "--max-steps", str(STEPS),
                "--export-on-stop", "--no-progress"]
    return ["ramvsnet", "train", "--preset", "synthetic-cpu", "--data", str(data), "--out", str(out), "--model",
            "ramvsnet", "--init", str(init), "--set", f"seed={seed}", "--set", "model.num_hypotheses=[64,32,8]",
            "--set", "lr=2e-4", "--set", "warmup_steps=20", "--set", "distance_start_epoch=0", "--set", "epochs=1",
            "--set", "lr_milestones=[]", "--max-steps", str(STEPS), "--export-on-stop", "--no-progress"]


def _run(command: list[str], log: Path) -> None:
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    command = [str(Path(sys.executable).parent / command[0]), *command[1:]]
    with open(log, "a") as out:
        subprocess.run(command, env=environment, stdout=out, stderr=subprocess.STDOUT, check=True)


def train(work: Path, init: Path, jobs: int = 2) -> None:
    """Renders the missing data and trains every variant without ``model.safetensors``, ``jobs`` at a time."""
    work.mkdir(parents=True, exist_ok=True)
    switch_sets = sorted({switches for _, switches, _ in VARIANTS})
    with ThreadPoolExecutor(jobs) as pool:
        list(pool.map(lambda s: None if data_folder(work, s).exists() else _run(synth_command(work, s),
                                                                                  work / "synth.out"), switch_sets))

    def one(variant: tuple[str, tuple[str, ...], int]) -> None:
        name, switches, seed = variant
        if not (work / name / "model.safetensors").exists():
            _run(train_command(name, seed, data_folder(work, switches), work, init), work / f"{name}.out")

    with ThreadPoolExecutor(jobs) as pool:
        list(pool.map(one, VARIANTS))


def evaluate(work: Path, init: Path, only: list[str] | None = None) -> dict[str, float]:
    """Scores ``start`` (``init``) and every trained variant (those in ``only``, when given); returns the flat
    ``switches_*`` keys."""
    import numpy as np

    from bench.ablation import _scene_metrics
    from bench.colmap_capture import capture_scene, sfm_scores
    from ramvsnet.pipeline import InferConfig, infer
    from ramvsnet.samples.motorcycle import write_motorcycle_scene
    from ramvsnet.training.theta_selection import validation_scenes

    rows = [("start", init)] + [(name, work / name / "model.safetensors") for name, _, _ in VARIANTS]
    rows = [(row, weights) for row, weights in rows if not only or row in only]
    flat: dict[str, float] = {}
    table = ["| variant | validation AbsRel | boundary | motorcycle AbsRel | boundary | ½ size AbsRel | "
             "capture AbsRel (SfM) | median rel |", "|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory(prefix="ramvsnet-switches-") as tmp:
        root = Path(tmp)
        validation = validation_scenes(root)
        moto = root / "motorcycle"
        write_motorcycle_scene(moto)
        capture = capture_scene(root / "capture")
        for row, weights in rows:
            if not weights.exists():
                print(f"switches: {row} is not trained ({weights} missing); left out", file=sys.stderr)
                continue
            options = {"weights": weights, "theta": THETA, "fusion_stages": FUSION_STAGES, "overwrite": True,
                       "progress": False}
            per_size = {}
            for size, scenes in validation.items():
                runs = [root / f"{row}_{size}_{scene.name}" for scene in scenes]
                for scene, run in zip(scenes, runs):
                    infer(scene, run, InferConfig(num_views=5, **options))
                per_size[size] = _scene_metrics(scenes, runs)
            metrics = {"validation": {key: {"abs_rel": float(np.mean([m[key]["abs_rel"] for m in per_size.values()]))}
                                      for key in ("all", "boundary")}}
            for data, extra in (("motorcycle", {}), ("motorcycle_half", {"max_size": 370})):
                infer(moto, root / f"{row}_{data}", InferConfig(num_views=2, **options, **extra))
                metrics[data] = _scene_metrics([moto], [root / f"{row}_{data}"])
            infer(capture, root / f"{row}_capture", InferConfig(num_views=5, **options))
            sfm = sfm_scores(root / f"{row}_capture", capture)
            for data, m in metrics.items():
                flat[f"switches_{data}_{row}_abs_rel"] = m["all"]["abs_rel"]
                flat[f"switches_{data}_{row}_abs_rel_boundary"] = m["boundary"]["abs_rel"]
            flat[f"switches_colmap_capture_{row}_abs_rel"] = float(sfm["abs_rel"])
            flat[f"switches_colmap_capture_{row}_median_rel"] = float(sfm["median_rel"])
            table.append(f"| {row} | {metrics['validation']['all']['abs_rel']:.4f} | "
                         f"{metrics['validation']['boundary']['abs_rel']:.4f} | "
                         f"{metrics['motorcycle']['all']['abs_rel']:.4f} | "
                         f"{metrics['motorcycle']['boundary']['abs_rel']:.4f} | "
                         f"{metrics['motorcycle_half']['all']['abs_rel']:.4f} | {float(sfm['abs_rel']):.4f} | "
                         f"{float(sfm['median_rel']):.4f} |")
            print(table[-1], file=sys.stderr, flush=True)
    print("\n".join(table), file=sys.stderr)
    return flat


def main() -> None:
    from ramvsnet.inference.bundled import bundled_weights

    parser = argparse.ArgumentParser(prog="python -m bench.synth_switches", description=__doc__.split("\n\n")[0])
    parser.add_argument("phase", choices=("train", "eval"))
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--init", type=Path, help="start weights (default: the bundled RA-MVSNet)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--only", nargs="+", metavar="ROW", help="eval: score only these rows (start, variants)")
    args = parser.parse_args()
    init = args.init or bundled_weights("ramvsnet")
    if args.phase == "train":
        train(args.work, init, args.jobs)
    else:
        print(json.dumps(evaluate(args.work, init, args.only), indent=2))


if __name__ == "__main__":
    main()
