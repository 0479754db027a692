"""Component ablation at small scale (issue 16): each of the paper's components switched on and off alone.

The shipped CasMVSNet and RA-MVSNet differ in two things at once (variance vs adaptive aggregation, and the distance
branch), and the shipped weights continue earlier training runs. This bench trains every variant of :data:`VARIANTS`
**from scratch** with the same data, seed, crops and number of steps, then scores them on held-out data, so each
row differs from another in one ``ModelConfig`` / ``LossConfig`` field:

* aggregation: variance vs adaptive (eq. 3), with and without the distance branch; eq. 3's sum divided by the
  summed view weights instead of N − 1 (``adaptive_normalization="weights"``), or by that sum floored at half the
  views (``"weights_floor"``); variance at the last stage only;
* the Recursive Feature Pyramid, on the baseline and on RA-MVSNet;
* the distance network: one head on the shared U-Net trunk vs a separate light 3D CNN;
* the distance term's units: scene units (S error × τ_s, shipped) vs tanh units;
* a second seed (data order, crops and initialisation) of the baseline and of RA-MVSNet, to show how much of a
  difference is run-to-run noise.

Small scale: ``synthetic-cpu`` crops (128×160, zoom ≤ 2×, N = 3), 32/16/8 planes, ``STEPS`` steps at lr 1e-3 after
50 warm-up steps, the distance term from step 0, on the capture-like training scenes of the shipped weights' second
round (``DATA_COMMANDS``). RA-MVSNet variants are scored with θ = 1 (plain expectation: what the distance
*supervision* does to the probability volume) and with the paper's θ = 0.1 at the last stage (what θ-fusion adds).
Held-out data as in ``bench.ablation``: 6 capture-like synthetic scenes at 256×320 (seed 1000), the motorcycle pair
at half size and the rendered COLMAP capture.

``python -m bench.components train --data DIR... --work DIR`` trains what is missing (two processes at one thread each;
resumable: an interrupted variant continues from its checkpoint); ``python -m bench.components eval --work DIR``
prints a markdown table and the JSON of ``components_<data>_<variant>_<metric>`` keys.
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

STEPS = 240
#: The training scenes (``ramvsnet synth``), as for the shipped weights' second round.
DATA_COMMANDS = (
    "ramvsnet synth DATA/dtuv --scenes 20 --views 20 --height 256 --width 320 --seed 0 --lightings 1 "
    "--rig dtu-varied --realistic",
    "ramvsnet synth DATA/orbit --scenes 10 --views 20 --height 256 --width 320 --seed 100 --lightings 1 --rig orbit "
    "--realistic",
    "ramvsnet synth DATA/stereo --scenes 10 --views 9 --height 256 --width 320 --seed 200 --lightings 1 --rig stereo "
    "--realistic",
)
COMMON = ("--preset", "synthetic-cpu", "--set", "model.num_hypotheses=[32,16,8]", "--set", "distance_start_epoch=0",
          "--set", "epochs=1", "--set", "lr_milestones=[]")
#: (name, --model, extra --set overrides, seed).
VARIANTS: tuple[tuple[str, str, tuple[str, ...], int], ...] = (
    ("cas_variance", "casmvsnet", (), 0),
    ("cas_adaptive", "casmvsnet", ("model.aggregation=adaptive",), 0),
    ("ra_adaptive", "ramvsnet", (), 0),
    ("ra_variance", "ramvsnet", ("model.aggregation=variance",), 0),
    ("ra_adaptive_rfp", "ramvsnet", ("model.rfp=true",), 0),
    ("cas_variance_seed1", "casmvsnet", (), 1),
    ("ra_adaptive_seed1", "ramvsnet", (), 1),
    ("ra_adaptive_separate_s", "ramvsnet", ("model.distance_network=separate",), 0),
    ("cas_variance_rfp", "casmvsnet", ("model.rfp=true",), 0),
    ("ra_adaptive_tanh_units", "ramvsnet", ("loss.distance_units=tanh",), 0),
    ("ra_adaptive_weights_norm", "ramvsnet", ("model.adaptive_normalization=weights",), 0),
    ("ra_adaptive_weights_floor", "ramvsnet", ("model.adaptive_normalization=weights_floor",), 0),
    ("ra_adaptive_last_variance", "ramvsnet", ('model.aggregation=["adaptive","adaptive","variance"]',), 0),
)
#: θ settings RA-MVSNet variants are scored at: (suffix, InferConfig fields).
THETAS = (("", {"theta": 1.0}), ("_theta0.1", {"theta": 0.1, "fusion_stages": "last"}))


def train_command(name: str, model: str, sets: tuple[str, ...], seed: int, data: list[Path], work: Path) -> list[str]:
    """The ``ramvsnet train`` command line of one variant (resumes when its checkpoint exists)."""
    out = work / name
    if (out / "checkpoint.safetensors").exists():
        return ["ramvsnet", "train", "--data", *map(str, data), "--out", str(out), "--resume", "--max-steps",
                str(STEPS), "--export-on-stop", "--quiet"]
    command = ["ramvsnet", "train", *COMMON, "--data", *map(str, data), "--out", str(out), "--model", model,
               "--set", f"seed={seed}", "--max-steps", str(STEPS), "--export-on-stop", "--quiet"]
    for override in sets:
        command += ["--set", override]
    return command


def train(data: list[Path], work: Path, jobs: int = 2) -> None:
    """Trains every variant without ``model.safetensors`` in ``work``, ``jobs`` at a time at one thread each."""
    work.mkdir(parents=True, exist_ok=True)
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    bin_dir = Path(sys.executable).parent

    def one(variant: tuple[str, str, tuple[str, ...], int]) -> None:
        name = variant[0]
        if (work / name / "model.safetensors").exists():
            return
        command = train_command(*variant, data, work)
        command[0] = str(bin_dir / "ramvsnet")
        with open(work / f"{name}.out", "a") as log:
            subprocess.run(command, env=environment, stdout=log, stderr=subprocess.STDOUT, check=True)

    with ThreadPoolExecutor(jobs) as pool:
        list(pool.map(one, VARIANTS))


def _score_rows(work: Path, only: list[str] | None = None) -> list[tuple[str, str, dict]]:
    """(row, variant, InferConfig fields) for every trained variant (of ``only``, when given)."""
    rows = []
    for name, model, _, _ in VARIANTS:
        if only and name not in only:
            continue
        weights = work / name / "model.safetensors"
        if not weights.exists():
            print(f"components: {name} is not trained ({weights} missing); left out", file=sys.stderr)
            continue
        for suffix, options in THETAS if model == "ramvsnet" else (("", {}),):
            rows.append((name + suffix, name, {"weights": weights, "model": model, **options}))
    return rows


def evaluate(work: Path, only: list[str] | None = None) -> dict[str, float]:
    """Scores every trained variant (of ``only``) on the held-out data; returns the flat ``components_*`` keys."""
    from bench.ablation import REALISTIC, SCENES, SEED, VIEWS, _scene_metrics
    from bench.colmap_capture import capture_scene, sfm_scores
    from ramvsnet.evaluation.run_depth import REGIONS
    from ramvsnet.pipeline import InferConfig, infer
    from ramvsnet.samples.motorcycle import write_motorcycle_scene
    from ramvsnet.synth.config import SynthConfig
    from ramvsnet.synth.scene_writer import generate_scenes

    rows = _score_rows(work, only)
    flat: dict[str, float] = {}
    table = ["| variant | realistic AbsRel | boundary | textureless | motorcycle ½ AbsRel | boundary | "
             "capture AbsRel (SfM) |", "|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory(prefix="ramvsnet-components-") as tmp:
        tmp_root = Path(tmp)
        config = SynthConfig(views=VIEWS, height=256, width=320, seed=SEED, lightings=1, **REALISTIC)
        scenes = sorted(generate_scenes(tmp_root / "realistic", config, SCENES))
        moto = tmp_root / "motorcycle"
        write_motorcycle_scene(moto)
        capture = capture_scene(tmp_root / "capture")
        for row, _, options in rows:
            runs = []
            for scene in scenes:
                runs.append(tmp_root / f"{row}_{scene.name}")
                infer(scene, runs[-1], InferConfig(num_views=5, overwrite=True, progress=False, **options))
            synthetic = _scene_metrics(scenes, runs)
            infer(moto, tmp_root / f"{row}_moto", InferConfig(num_views=2, overwrite=True, progress=False,
                                                              max_size=370, **options))
            motorcycle = _scene_metrics([moto], [tmp_root / f"{row}_moto"])
            infer(capture, tmp_root / f"{row}_capture", InferConfig(num_views=5, overwrite=True, progress=False,
                                                                    **options))
            sfm = sfm_scores(tmp_root / f"{row}_capture", capture)
            for data, metrics in (("realistic_256x320", synthetic), ("motorcycle_half", motorcycle)):
                flat[f"components_{data}_{row}_abs_rel"] = metrics["all"]["abs_rel"]
                for region in REGIONS:
                    flat[f"components_{data}_{row}_abs_rel_{region}"] = metrics[region]["abs_rel"]
            flat[f"components_colmap_capture_{row}_abs_rel"] = float(sfm["abs_rel"])
            table.append(f"| {row} | {synthetic['all']['abs_rel']:.4f} | {synthetic['boundary']['abs_rel']:.4f} | "
                         f"{synthetic['textureless']['abs_rel']:.4f} | {motorcycle['all']['abs_rel']:.4f} | "
                         f"{motorcycle['boundary']['abs_rel']:.4f} | {float(sfm['abs_rel']):.4f} |")
            print(table[-1], file=sys.stderr, flush=True)
    for name, _, _, _ in VARIANTS:
        if only and name not in only:
            continue
        log = work / name / "log.jsonl"
        if log.exists():
            lines = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
            tail = lines[-max(1, len(lines) // 10):]
            flat[f"components_train_{name}_depth_l1_stage3_last10pct"] = sum(e["depth"][-1] for e in tail) / len(tail)
    print("\n".join(table), file=sys.stderr)
    return flat


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.components", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="phase", required=True)
    train_parser = sub.add_parser("train")
    train_parser.add_argument("--data", type=Path, nargs="+", required=True)
    train_parser.add_argument("--work", type=Path, required=True)
    train_parser.add_argument("--jobs", type=int, default=2)
    eval_parser = sub.add_parser("eval")
    eval_parser.add_argument("--work", type=Path, required=True)
    eval_parser.add_argument("--only", nargs="+", help="score only these variants")
    args = parser.parse_args()
    if args.phase == "train":
        train(args.data, args.work, args.jobs)
    else:
        print(json.dumps(evaluate(args.work, args.only), indent=2))


if __name__ == "__main__":
    main()
