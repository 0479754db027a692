"""Calibrating RA-MVSNet's distance volumes on validation scenes: an offset per stage, folded into the heads.

A short CPU training leaves S slightly off its target, the same way everywhere. With the round-17 weights the
last stage's distance at the GT surface has a median of −0.15 plane spacings: its zero crossing lies 0.21 spacings
in front of GT on the validation scenes, and 0.24 and 0.54 mm in front on two 20-view mesh scenes (seeds 1234 and
777, 1.7 mm spacing). The SDF mesh, which sits where the views' distances average to zero
(:mod:`ramvsnet.meshing.distance_integration`), inherits the offset. S also falls through the surface at 0.74
spacings per plane, where its sided-distance target falls at 1.05 (median over the same pixels; a Euclidean
distance grows faster along the ray than the depth does), so τ · atanh(S) understates distances by about 30 %.

Each stage's distance output is ``S = tanh(x)``, with ``x`` the output conv's value and the target
``tanh(dist / τ_s)``, τ_s = ``sdf_scale_planes`` (τ) spacings of the stage. Adding β_s / τ to that conv's bias,
and optionally multiplying its weights and that bias by α_s, gives S' = tanh(α_s · (x + β_s / τ)): every distance
of the stage shifts by β_s spacings (and scales by α_s). Nothing else of the network changes.

How β_s (and α_s) are chosen, per stage s:

1. infer the validation scenes of :mod:`ramvsnet.training.theta_selection` (``synth`` seed 500, 3 scenes × 10
   views at 128×160 and 256×320, ``--realistic --rig dtu-varied``, neither training nor test scenes), N = 5;
2. take every pixel whose GT depth lies inside the stage's window and whose stage depth (the plain expectation
   over the stage's planes) is within one spacing of GT. The depth condition keeps the pixels where the stage
   found the right surface, so a wrong match (which the mesh's consistency masks also drop) does not enter. At
   each such pixel read, between the two planes around GT:
   - the distance S gives at the GT depth, τ · atanh(S) interpolated linearly along the ray, in spacings (the
     value the SDF mesh's integration reads there; 0 if S were right);
   - its slope, τ · (atanh S_{k+1} − atanh S_k), in spacings per plane (−1 for a distance measured in depth;
     the sided-distance target's own median there is −1.05);
3. β_s = −(median distance), pooled over both scales; with ``--gain`` also α_s = −1 / (median slope), else 1.
   Afterwards the medians are 0 and −1 exactly (a shift and a positive scale move the median with them).

The gain is off by default. Measured with the round-17 weights (bench/RESULTS.md, 2026-12-23, ninth session):
both rules narrow the SDF mesh's gap to the TSDF baseline on both mesh scenes by the same amount on average
(offset alone: 0.035 → 0.006 and 0.071 → 0.025 mm; with the gain: → −0.002 and → 0.033 mm), but the gain makes
|S| larger, so θ = 0.3 at the last stage starts to cut planes, and ``theta_selection`` then moves θ to 0.5, where
the last stage keeps every plane. The offset alone leaves θ's choice and the depth maps as they were.

The zero crossing's own error (crossing − GT) is reported before and after. Each rule is one statistic fitted
once on the validation scenes; it does not look at any mesh or test scene. S also drives θ-fusion (planes with
|S| ≤ θ), so θ should be chosen again after a calibration (``theta_selection``); the shipped cards' command chain
does so.

``python -m ramvsnet.training.distance_calibration WEIGHTS [--gain] [--write OUT.safetensors]`` prints the
calibration and the errors before (and, with ``--write``, after) as JSON; with ``--write`` it saves the calibrated
weights and the record under ``distance_calibration`` in the card, plus the card as ``OUT.json`` (both
atomically).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from torch import nn

    from ramvsnet.data.scene_folder import SceneFolder
    from ramvsnet.inference.run_folder import RunFolder, StageVolumes

__all__ = ["StageCalibration", "StageCrossing", "apply_calibration", "crossing_errors", "fit", "measure",
           "summarise", "write_calibration"]

#: Pixels whose stage depth is within this many spacings of GT are the ones the crossing error is taken over.
INLIER_SPACINGS = 1.0


@dataclass(frozen=True)
class StageCrossing:
    """One stage's distance errors over the validation pixels, in plane spacings of that stage.

    Attributes:
        distance_median: median over the pixels of the distance S gives at the GT depth, τ · atanh(S) interpolated
            along the ray (0 when S is right there; < 0: S says the GT point lies behind the surface, so its
            zero crossing is in front of GT).
        slope_median: median of S's distance slope at the GT depth, τ · (atanh S_{k+1} − atanh S_k) between the two
            planes around GT, in spacings per plane (the target's is −1; above −1: S is flatter than its target,
            so τ · atanh(S) understates distances).
        crossing_median: median of (S's zero crossing − GT depth), the same sign as ``distance_median``.
        crossing_median_abs: median of |zero crossing − GT depth|.
        pixels: how many pixels entered.
    """

    distance_median: float
    slope_median: float
    crossing_median: float
    crossing_median_abs: float
    pixels: int


@dataclass(frozen=True)
class StageCalibration:
    """What one stage's distance output becomes: S' = tanh(gain · (atanh S + offset_planes / τ)).

    Attributes:
        gain: α_s = −1 / ``slope_median`` (> 0), so that the median slope at the surface is the target's, or 1
            (the default rule).
        offset_planes: β_s = −``distance_median``, plane spacings, so that the median distance at GT is 0.
    """

    gain: float
    offset_planes: float


@dataclass(frozen=True)
class _PixelErrors:
    """One stage's per-pixel errors (float64, spacings): S's distance at the GT depth, its slope there, and the
    zero-crossing error where S crosses zero inside the window (NaN elsewhere)."""

    distance: np.ndarray
    slope: np.ndarray
    crossing: np.ndarray

    @staticmethod
    def concat(parts: list[_PixelErrors]) -> _PixelErrors:
        def joined(name: str) -> np.ndarray:
            return np.concatenate([getattr(p, name) for p in parts]) if parts else np.zeros(0)

        return _PixelErrors(joined("distance"), joined("slope"), joined("crossing"))


def _stage_errors(stage: StageVolumes, gt: np.ndarray, tau: float) -> _PixelErrors:
    """Step 2 of the module docstring for one stage of one view; ``gt`` at the stage's size."""
    from ramvsnet.evaluation.distance_surface import distance_zero_depth
    from ramvsnet.inference.run_folder import MAX_SDF_MAGNITUDE

    hypotheses = stage.hypotheses.astype(np.float64)
    planes = hypotheses.shape[0]
    spacing = hypotheses[1] - hypotheses[0]
    depth = (stage.prob.astype(np.float64) * hypotheses).sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (gt - hypotheses[0]) / spacing  # GT's place along the window, in planes
        inside = (gt > 0) & (spacing > 0) & (t >= 0) & (t <= planes - 1)
        keep = inside & (np.abs(depth - gt) < INLIER_SPACINGS * spacing)
    t = np.where(keep, t, 0.0)
    low = np.minimum(np.floor(t).astype(np.int64), planes - 2)[None]
    frac = t - low[0]
    x = np.arctanh(np.clip(stage.sdf.astype(np.float64), -MAX_SDF_MAGNITUDE, MAX_SDF_MAGNITUDE))
    x_low, x_high = np.take_along_axis(x, low, 0)[0], np.take_along_axis(x, low + 1, 0)[0]
    crossing = distance_zero_depth(stage.sdf, stage.hypotheses).astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing_error = np.where(crossing > 0, (crossing - gt) / spacing, np.nan)
    return _PixelErrors(distance=(tau * ((1 - frac) * x_low + frac * x_high))[keep],
                        slope=(tau * (x_high - x_low))[keep], crossing=crossing_error[keep])


def crossing_errors(run: RunFolder, scene: SceneFolder, tau: float) -> list[_PixelErrors]:
    """Per stage, the errors of every view of ``run`` that has GT (step 2 of the module docstring), with τ =
    ``tau`` plane spacings; concatenated over the views. GT is brought to each stage's size as ``eval`` brings it
    to a run's (:func:`ramvsnet.data.transforms.resize_nearest`)."""
    from ramvsnet.data.transforms import resize_nearest

    per_view: list[list[_PixelErrors]] = []
    for view in run.info().view_ids:
        gt_full = scene.views[view].load_depth() if view in scene.views else None
        if gt_full is None:
            continue
        errors = []
        for stage in run.read_volumes(view):
            if stage.sdf is None:
                raise ValueError(f"{run.volumes_path(view)} has no distance volume")
            gt = resize_nearest(gt_full, *stage.sdf.shape[1:])
            errors.append(_stage_errors(stage, gt.astype(np.float64), tau))
        per_view.append(errors)
    return [_PixelErrors.concat(list(stage)) for stage in zip(*per_view)]


def measure(weights: Path, scenes: list[Path], work: Path) -> list[StageCrossing]:
    """Infers ``scenes`` with ``weights`` (N = 5, volumes saved, under ``work``) and pools each stage's crossing
    errors over them, τ taken from the weights' config."""
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.models.weights import read_config
    from ramvsnet.pipeline import InferConfig, infer

    tau = float(read_config(weights).sdf_scale_planes)
    per_scene = []
    for folder in scenes:
        out = work / f"run_{folder.parent.name}_{folder.name}"
        infer(folder, out, InferConfig(weights=weights, num_views=5, save_volumes=True, overwrite=True,
                                       progress=False))
        per_scene.append(crossing_errors(RunFolder.open(out), load_scene_folder(folder), tau))
    return [summarise(_PixelErrors.concat(list(stage))) for stage in zip(*per_scene)]


def summarise(errors: _PixelErrors) -> StageCrossing:
    """The medians of one stage's pooled pixel errors."""
    if errors.distance.size == 0:
        raise ValueError("no validation pixel has GT inside the stage's window and a stage depth near it")
    crossing = errors.crossing[np.isfinite(errors.crossing)]
    return StageCrossing(distance_median=float(np.median(errors.distance)),
                         slope_median=float(np.median(errors.slope)),
                         crossing_median=float(np.median(crossing)) if crossing.size else float("nan"),
                         crossing_median_abs=float(np.median(np.abs(crossing))) if crossing.size else float("nan"),
                         pixels=int(errors.distance.size))


def fit(stages: list[StageCrossing], gain: bool = False) -> tuple[StageCalibration, ...]:
    """Step 3 of the module docstring: per stage, the offset that makes the median distance at GT 0, and with
    ``gain`` also the gain that makes the median slope −1 (else gain 1).

    Raises:
        ValueError: with ``gain``, a stage whose S does not fall through the surface (median slope ≥ 0).
    """
    out = []
    for s, stage in enumerate(stages, 1):
        if gain and not stage.slope_median < 0:
            raise ValueError(f"stage {s}'s distance does not fall through the surface (median slope "
                             f"{stage.slope_median:.3g} per plane); its gain cannot be calibrated")
        out.append(StageCalibration(gain=-1.0 / stage.slope_median if gain else 1.0,
                                    offset_planes=-stage.distance_median))
    return tuple(out)


def _output_convs(model: object) -> list[nn.Conv3d]:
    """The conv whose output is tanh'd into S, per stage (the head's conv, or the separate network's last)."""
    if getattr(model, "distance_heads", None) is not None:
        return [head.conv for head in model.distance_heads]
    if getattr(model, "distance_networks", None) is not None:
        return [network.layers[-1] for network in model.distance_networks]
    raise ValueError("the model has no distance branch")


def apply_calibration(model: object, calibration: tuple[StageCalibration, ...]) -> None:
    """Folds each stage's calibration into its distance output conv, in place: weight · α, (bias + β/τ) · α, so
    S = tanh(α · (x + β / τ)) for the conv's old output x."""
    import torch

    convs = _output_convs(model)
    if len(calibration) != len(convs):
        raise ValueError(f"{len(calibration)} calibrations for {len(convs)} stages")
    tau = float(model.config.sdf_scale_planes)
    with torch.no_grad():
        for conv, stage in zip(convs, calibration):
            conv.weight.mul_(float(stage.gain))
            conv.bias.add_(float(stage.offset_planes) / tau).mul_(float(stage.gain))


def write_calibration(weights: Path, out: Path, calibration: tuple[StageCalibration, ...],
                      before: list[StageCrossing], after: list[StageCrossing] | None) -> Path:
    """Saves ``weights`` with ``calibration`` folded in as ``out`` (and ``out.json``), the record in the card."""
    from ramvsnet.models.weights import load_model, read_card, save_weights_and_card
    from ramvsnet.training.theta_selection import SCENES, SIZES, SYNTH_SWITCHES, VALIDATION_SEED, VIEWS

    model = load_model(weights)
    apply_calibration(model, calibration)
    card = read_card(weights)
    record = {
        "stages": [asdict(stage) for stage in calibration],
        "how": ("python -m ramvsnet.training.distance_calibration: S_s becomes tanh(α_s (atanh S_s + β_s / τ)), "
                "folded into the stage's distance output conv; over validation pixels whose GT lies inside the "
                f"stage's window and whose stage depth is within {INLIER_SPACINGS:g} spacing of GT, β_s = −median "
                "of the distance S gives at the GT depth (τ · atanh S interpolated along the ray, plane spacings) "
                "and α_s = 1, or with --gain −1 / median of its slope there (τ · Δ atanh S per plane); validation "
                "scenes: ramvsnet "
                f"synth --scenes {SCENES} --views {VIEWS} --seed "
                f"{VALIDATION_SEED} --lightings 1 {' '.join(SYNTH_SWITCHES)} at "
                f"{', '.join(f'{h}x{w}' for h, w in SIZES)}, N = 5"),
        "before": [asdict(stage) for stage in before],
    }
    if after is not None:
        record["after"] = [asdict(stage) for stage in after]
    previous = card.get("distance_calibration")
    if previous is not None:
        record["previous"] = previous
    card["distance_calibration"] = record
    return save_weights_and_card(model, out, card)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ramvsnet.training.distance_calibration", description=__doc__)
    parser.add_argument("weights", type=Path, help="RA-MVSNet weights (.safetensors)")
    parser.add_argument("--write", type=Path, metavar="OUT.safetensors",
                        help="save the calibrated weights (may equal WEIGHTS); then measure them again")
    parser.add_argument("--gain", action="store_true",
                        help="also scale each stage's distances so that S's median slope at GT is -1 spacing per plane")
    args = parser.parse_args(argv)
    from ramvsnet.errors import InputError
    from ramvsnet.training.theta_selection import require_distance_branch, validation_scenes

    try:
        require_distance_branch(args.weights, "there is nothing to calibrate")
        with tempfile.TemporaryDirectory(prefix="ramvsnet-distance-calibration-") as tmp:
            work = Path(tmp)
            scenes = [folder for folders in validation_scenes(work).values() for folder in folders]
            before = measure(args.weights, scenes, work)
            calibration = fit(before, gain=args.gain)
            after = None
            if args.write is not None:
                with tempfile.TemporaryDirectory(prefix="ramvsnet-calibrated-") as staged:
                    staged_path = Path(staged) / "calibrated.safetensors"
                    write_calibration(args.weights, staged_path, calibration, before, None)
                    after = measure(staged_path, scenes, work)
                write_calibration(args.weights, args.write, calibration, before, after)
    except (InputError, ValueError) as error:
        print(f"distance_calibration: error: {args.weights}: {error}" if isinstance(error, ValueError)
              else f"distance_calibration: error: {error}", file=sys.stderr)
        return 2
    report = {"stages": [asdict(s) for s in calibration], "before": [asdict(s) for s in before]}
    if after is not None:
        report["after"] = [asdict(s) for s in after]
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
