"""Paired comparison of training arms on ``bench.ablation``'s held-out sets with depth GT.

An *arm* is one training recipe, given as the weights files of its runs, one per training seed, in the same seed
order for every arm. Each file is scored exactly as ``bench.ablation`` scores the shipped weights (the same scenes,
views, regions and pooled metrics; its θ, fused stages and plane rule from the file), and every arm after the first
is reported as its change against the first arm's run **of the same position** (the same seed), per set and region.
A run-to-run difference between two seeds can be larger than the effect of a change (bench/RESULTS.md, twelfth
session: ±11 % on the motorcycle pair); pairing by seed, and a near-null arm beside the others, is how to tell them
apart.

    python -m bench.arms --arm eq3=runs/a_s10/model.safetensors,runs/a_s11/model.safetensors \\
                         --arm weighted=runs/b_s10/model.safetensors,runs/b_s11/model.safetensors \\
                         [--sets motorcycle motorcycle_half] [--work DIR]

An arm may also set ``infer`` options after its files, ``NAME=W1,W2;upscale=2`` or
``NAME=W1,W2;upscale=2;upscale_at=edges`` (:data:`ARM_OPTIONS`): the same weights at another inference setting,
cached apart.

prints a markdown table to stderr and the scores as JSON to stdout: ``{"sets": [...], "arms": {name: [{"weights":
path, "sha256": digest, "scores": {set: {"all": AbsRel, "boundary": ..., "textureless": ..., "other": ...,
"occluded": ..., "unoccluded": ..., "median_ae": ..., "median_ae_occluded": ..., "median_ae_unoccluded": ...}}},
...]}}`` (the occluded pixels and the rest on the synthetic sets only). With ``--work`` the held-out scenes and
each file's scores are kept there (scores by the file's sha256 and :data:`SCORE_VERSION`), so a later call with
another arm reruns only what is new; the key is the file, not the code, so empty ``DIR/scores`` after changing
inference or evaluation. A file takes about 75 s on 2 cores for all five sets once the scenes exist (the first
call renders them).

``--sets colmap_capture`` adds ``bench.ablation``'s COLMAP-capture row: one rendered hand-held orbit exported as a
COLMAP model and imported, scored against its SfM points as the held-out real capture is (:data:`SFM_METRICS`:
``all`` is the AbsRel at the points, ``median_rel`` and ``within_1pct`` the rest; higher is better for the last).
A few seconds a file once the capture exists. ``colmap_capture_512x640`` is two such captures at 512×640 (scene
seeds 2000 and 2100), pooled: a capture's size, where the adaptive aggregation's effects differ from 256×320's
(bench/RESULTS.md, sixteenth session); about 40 s a file.

``--sets dtu_512x640 dtu_864x1152`` adds DTU's geometry at DTU's sizes (``bench.plane_counts``' scenes and
reference views, every file at the same plane counts: :func:`dtu_sets`), where the view weights' effect on
occluded pixels is largest (bench/RESULTS.md, thirteenth to fifteenth sessions); about a minute a file each on 2
cores, the first call's rendering included.
On so few scenes their AbsRel is carried by a tail of gross errors on occluded pixels: the shipped file on one
512×640 scene scores 0.0086 to 0.0112 over stage-1 counts 145 to 153 while its median moves by 1 %, so compare
their medians, and their AbsRel only beyond that spread.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from bench import colmap_capture, plane_counts
from bench.ablation import HELD_OUT_SETS, VISIBILITY, HeldOutSet, _scene_metrics, held_out_sets, infer_scenes
from ramvsnet.errors import InputError
from ramvsnet.evaluation.run_depth import REGIONS
from ramvsnet.io.atomic import atomic_path

#: The numbers kept per set: pooled AbsRel over all GT pixels, per region, over the occluded pixels and the rest
#: (sets whose every view has GT depth), and the median absolute error, overall and over those two.
METRICS = ("all", *REGIONS, *VISIBILITY, "median_ae", *(f"median_ae_{part}" for part in VISIBILITY))
#: The numbers kept for a set scored against SfM points (``colmap_capture``): AbsRel at the points as ``all``, the
#: median relative error, and the share of points within 1 %.
SFM_METRICS = ("all", "median_rel", "within_1pct")
#: The sets scored against SfM points, asked for by name only: ``bench.ablation``'s COLMAP capture, and two at
#: 512×640: {name: ((height, width), scene seeds)}.
CAPTURE_SETS = {"colmap_capture": (colmap_capture.SIZE, (colmap_capture.SEED,)),
                "colmap_capture_512x640": (colmap_capture.LARGE_SIZE, colmap_capture.LARGE_SEEDS)}
#: Bumped when what a set's score holds changes, so that cached scores of an older version are computed again.
SCORE_VERSION = 3
#: DTU's geometry at DTU's sizes, asked for by name only: ``bench.plane_counts``' scenes and reference views.
DTU_SETS = {f"dtu_{size.name}": size for size in plane_counts.SIZES}
#: Every set ``--sets`` accepts; the default is ``bench.ablation``'s held-out sets.
ARM_SETS = (*HELD_OUT_SETS, *CAPTURE_SETS, *DTU_SETS)


#: Inference options an arm may set after its files (``NAME=W1,W2;upscale=2``): {name: type}.
ARM_OPTIONS = {"upscale": int, "upscale_at": str}


@dataclass(frozen=True)
class Arm:
    """name: how the arm is printed; weights: its runs' weights files, one per seed, in seed order; options:
    ``infer`` options its files run with (:data:`ARM_OPTIONS`), as sorted (name, value) pairs."""

    name: str
    weights: tuple[Path, ...]
    options: tuple[tuple[str, int | str], ...] = ()

    @property
    def tag(self) -> str:
        """The options in a score cache file's name ("" without options)."""
        return "".join(f".{key}{value}" for key, value in self.options)


def parse_arm(text: str) -> Arm:
    """``"NAME=W1,W2,...[;OPTION=VALUE...]"`` → :class:`Arm`; InputError naming ``--arm`` when malformed, an option
    unknown or a file missing."""
    name, sep, rest = text.partition("=")
    name = name.strip()
    files, *option_texts = rest.split(";")
    paths = tuple(Path(f.strip()) for f in files.split(",") if f.strip())
    if not sep or not name or not paths:
        raise InputError("--arm", text, "expects NAME=WEIGHTS[,WEIGHTS...][;OPTION=VALUE...]")
    options = {}
    for option in option_texts:
        key, eq, value = option.partition("=")
        key = key.strip()
        if not eq or key not in ARM_OPTIONS:
            raise InputError("--arm", text, f"options are {', '.join(f'{k}=VALUE' for k in ARM_OPTIONS)}, got "
                                            f"{option!r}")
        try:
            options[key] = ARM_OPTIONS[key](value.strip())
        except ValueError:
            raise InputError("--arm", text, f"{key} needs a {ARM_OPTIONS[key].__name__}, got {value!r}") from None
    for path in paths:
        if not path.is_file():
            raise InputError(path, "--arm", "no such weights file")
    return Arm(name, paths, tuple(sorted(options.items())))


def dtu_sets(work: Path, names: tuple[str, ...],
             sizes: dict[str, plane_counts.SizeSet] = DTU_SETS) -> dict[str, HeldOutSet]:
    """The named DTU-size sets, their scenes under ``work`` (kept where a previous call wrote them).

    Every file of every arm runs at the same plane counts, N = 5: stage 1 at the median over the set's scenes of
    what ``infer``'s default rule gives the *bundled* RA-MVSNet weights (a fine-tune's own card would ask for
    another count, and the arms would differ by more than their training), stages 2–3 at its trained counts. The
    counts are fixed by the bundled card when the set is built, so empty ``DIR/scores`` after the bundled weights
    change."""
    from ramvsnet.data.scene_folder import load_scene_folder

    sets: dict[str, HeldOutSet] = {}
    for name in names:
        size = sizes[name]
        scenes = plane_counts.render_size(work / name, size)
        loaded = [load_scene_folder(scene) for scene in scenes]
        rules = [plane_counts.rule_planes(scene, "ramvsnet") for scene in loaded]
        planes = tuple(int(statistics.median(rule[stage] for rule in rules)) for stage in range(3))
        view_ids = loaded[0].view_ids
        extra = {"planes": planes, "views": plane_counts.spread_references(view_ids, size.references)}
        sets[name] = HeldOutSet(tuple(scenes), plane_counts.NUM_VIEWS, extra)
    return sets


def capture_set(work: Path, name: str = "colmap_capture") -> HeldOutSet:
    """The captures of ``CAPTURE_SETS[name]`` under ``work/name`` (kept where a previous call imported them), N = 5."""
    size, seeds = CAPTURE_SETS[name]
    return HeldOutSet(tuple(colmap_capture.capture_scenes(work / name, size, seeds)), 5, sfm=True)


def score_weights(weights: Path, sets: dict[str, HeldOutSet], work: Path,
                  options: dict | None = None) -> dict[str, dict[str, float]]:
    """One weights file on each set: {set: {metric: value}} (``METRICS``, or ``SFM_METRICS`` for a set scored
    against SfM points), ``infer`` ``options`` besides the set's own. With ``upscale`` the sets' fixed stage-1
    counts give way to ``infer``'s rule, which keeps the trained step at the network's size. Its run folders are
    made under ``work`` and removed once scored."""
    options = dict(options or {})
    scores: dict[str, dict[str, float]] = {}
    runs_root = Path(tempfile.mkdtemp(prefix="runs-", dir=work))
    try:
        for name, held_out in sets.items():
            extra = dict(held_out.extra)
            if options.get("upscale", 1) > 1:
                extra.pop("planes", None)
            runs = infer_scenes(held_out.scenes, runs_root, name, weights=weights, num_views=held_out.views,
                                **extra, **options)
            if held_out.sfm:
                sfm = colmap_capture.pooled_sfm_scores(zip(runs, held_out.scenes, strict=True))
                scores[name] = {"all": float(sfm["abs_rel"]), "median_rel": float(sfm["median_rel"]),
                                "within_1pct": float(sfm["within_1pct"])}
                continue
            metrics = _scene_metrics(list(held_out.scenes), runs)
            scores[name] = {region: float(metrics[region]["abs_rel"])
                            for region in ("all", *REGIONS, *VISIBILITY) if region in metrics}
            scores[name]["median_ae"] = float(metrics["all"]["median_ae"])
            for part in VISIBILITY:
                if part in metrics:
                    scores[name][f"median_ae_{part}"] = float(metrics[part]["median_ae"])
    finally:
        shutil.rmtree(runs_root, ignore_errors=True)
    return scores


def paired_changes(base: list[dict[str, dict[str, float]]], other: list[dict[str, dict[str, float]]],
                   set_name: str, metric: str) -> list[float]:
    """Relative change of ``other``'s runs against ``base``'s run of the same position, one per pair."""
    return [o[set_name][metric] / b[set_name][metric] - 1.0 for b, o in zip(base, other, strict=True)]


def markdown(arms: list[Arm], scores: dict[str, list[dict[str, dict[str, float]]]], sets: list[str]) -> str:
    """The first arm's values per seed, and every other arm's paired change per seed and its mean."""
    first = arms[0].name
    head = "| " + " | ".join(["set", "metric", f"{first} (per seed)",
                               *(f"{arm.name}: change per seed | mean" for arm in arms[1:])]) + " |"
    rows = [head, "|" + "---|" * (3 + 2 * (len(arms) - 1))]
    for set_name in sets:
        for metric in dict.fromkeys((*METRICS, *SFM_METRICS)):
            if any(metric not in run[set_name] for runs in scores.values() for run in runs):
                continue  # e.g. the occluded pixels of a set without GT in its source views
            base = " / ".join(f"{run[set_name][metric]:.4g}" for run in scores[first])
            cells = []
            for arm in arms[1:]:
                changes = paired_changes(scores[first], scores[arm.name], set_name, metric)
                cells.append(" / ".join(f"{100 * c:+.1f}" for c in changes) + " %")
                cells.append(f"{100 * sum(changes) / len(changes):+.1f} %")
            rows.append(f"| {set_name} | {metric} | {base} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def run(arms: list[Arm], set_names: tuple[str, ...] = HELD_OUT_SETS, work: Path | None = None,
        sets: dict[str, HeldOutSet] | None = None) -> dict:
    """Scores every arm's files (cached by digest under ``work``) and returns the JSON object described above.
    ``sets`` replaces the held-out sets (tests pass tiny ones)."""
    import torch

    from ramvsnet.io.digest import sha256_of

    if not arms:
        raise InputError("--arm", "", "give at least one arm")
    counts = {len(arm.weights) for arm in arms}
    if len(counts) != 1:
        raise InputError("--arm", "", "every arm needs as many weights files as the first (one per seed, "
                                      f"paired by position); got {[len(arm.weights) for arm in arms]}")
    if len({arm.name for arm in arms}) != len(arms):
        raise InputError("--arm", "", "arm names must differ")
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory(prefix="ramvsnet-arms-") as tmp:
        root = Path(work) if work is not None else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        if sets is None:
            built = {**held_out_sets(root / "data", tuple(name for name in set_names if name in HELD_OUT_SETS)),
                     **dtu_sets(root / "data", tuple(name for name in set_names if name in DTU_SETS))}
            for name in CAPTURE_SETS:
                if name in set_names:
                    built[name] = capture_set(root / "data", name)
            sets = {name: built[name] for name in set_names}
        cache = root / "scores"
        cache.mkdir(exist_ok=True)
        out: dict[str, list[dict]] = {}
        for arm in arms:
            out[arm.name] = []
            for weights in arm.weights:
                digest = sha256_of(weights)
                cached = cache / f"{digest}{arm.tag}.v{SCORE_VERSION}.json"
                scores = json.loads(cached.read_text()) if cached.exists() else {}
                missing = {name: held for name, held in sets.items() if name not in scores}
                if missing:
                    scores.update(score_weights(weights, missing, root, dict(arm.options)))
                    with atomic_path(cached) as partial:
                        partial.write_text(json.dumps(scores, indent=1))
                out[arm.name].append({"weights": str(weights), "sha256": digest, "options": dict(arm.options),
                                      "scores": {name: scores[name] for name in sets}})
    return {"sets": list(sets), "arms": out}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.arms", description=__doc__.split("\n\n")[0])
    parser.add_argument("--arm", action="append", default=[], metavar="NAME=W1[,W2...][;upscale=F][;upscale_at=edges]",
                        help="an arm: its weights files, one per seed, in the same seed order for every arm; "
                             "after ';' the infer options its files run with")
    parser.add_argument("--sets", nargs="+", default=list(HELD_OUT_SETS), choices=ARM_SETS,
                        help="held-out sets to score (default: bench.ablation's with depth GT; colmap_capture "
                             "is its COLMAP capture, scored against SfM points, colmap_capture_512x640 two at "
                             "512x640; dtu_512x640 and dtu_864x1152 "
                             "are bench.plane_counts' scenes, about a minute a file each)")
    parser.add_argument("--work", type=Path, default=None, help="keep held-out scenes and scores here")
    args = parser.parse_args(argv)
    try:
        arms = [parse_arm(text) for text in args.arm]
        result = run(arms, tuple(args.sets), args.work)
    except InputError as exc:
        print(f"python -m bench.arms: error: {exc}", file=sys.stderr)
        return 2
    scores = {name: [run_["scores"] for run_ in runs] for name, runs in result["arms"].items()}
    print(markdown(arms, scores, result["sets"]), file=sys.stderr)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
