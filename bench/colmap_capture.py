"""A hand-held-capture-like scene through COLMAP and back: depth scored at SfM points, as on a real capture.

:func:`capture_scene` renders one synthetic scene with ``ramvsnet synth --rig orbit --realistic --lightings 1``
(a ring of hand-held views, photometric camera effects, shadows and specular materials), writes it as a binary
COLMAP model with :func:`ramvsnet.importers.colmap_export.export_colmap` (2000 GT pixels per view back-projected as
SfM points, moved by 0.3 px of triangulation noise) and imports that with ``ramvsnet import colmap``. The imported
scene has no GT depth, only ``sfm/``, so :func:`sfm_scores` scores a run the way ``ramvsnet eval`` does on a real
COLMAP capture (:func:`ramvsnet.evaluation.sfm_metrics.sfm_depth_metrics`).

``python -m bench.colmap_capture`` builds the capture (20 views, 256×320, seed 2000) in a temporary folder, runs
``infer --views 5`` with both bundled models (``ramvsnet``, ``casmvsnet``) and prints JSON: per model abs_rel,
median_rel, within_1pct (and the point count and coverage), plus wall seconds of each step.
``--radial-distortion K`` renders the same capture through a ``SIMPLE_RADIAL`` lens with that k and imports it
with ``--undistort`` (pycolmap's undistorter), as a capture straight from COLMAP's mapper would be.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.evaluation.sfm_metrics import sfm_depth_metrics
from ramvsnet.importers.colmap_export import export_colmap
from ramvsnet.inference.run_folder import RunFolder

__all__ = ["capture_scene", "capture_scenes", "pooled_sfm_scores", "sfm_scores"]

MODELS = ("ramvsnet", "casmvsnet")
#: The capture: views, (height, width), seed, SfM points per view, their noise in pixels.
VIEWS, SIZE, SEED, POINTS_PER_VIEW, POINT_NOISE_PX = 20, (256, 320), 2000, 2000, 0.3
#: The captures at a capture's size: (height, width) and scene seeds, scored pooled (``bench.ablation``'s
#: ``colmap_capture_512x640`` row, ``bench.arms --sets colmap_capture_512x640``).
LARGE_SIZE, LARGE_SEEDS = (512, 640), (2000, 2100)


def capture_scene(work: Path, views: int = VIEWS, height: int = SIZE[0], width: int = SIZE[1],
                  seed: int = SEED, radial_distortion: float = 0.0) -> Path:
    """Render, export and import one capture under ``work``; returns the imported scene folder (``work/scene``,
    with ``sfm/``). ``work/synth/scene_0000`` holds the rendered scene (with GT), ``work/colmap`` the model; with
    ``radial_distortion`` k the model has SIMPLE_RADIAL cameras and lens-distorted images, imported with
    ``undistort``."""
    from ramvsnet.importers.colmap import ColmapImportConfig, import_colmap
    from ramvsnet.synth.config import SynthConfig
    from ramvsnet.synth.scene_writer import generate_scenes

    work = Path(work)
    # ramvsnet synth ... --rig orbit --realistic --lightings 1 (realistic = photometric + shadows)
    generate_scenes(work / "synth", SynthConfig(views=views, height=height, width=width, seed=seed, lightings=1,
                                                photometric=True, shadows=True, rig="orbit"), 1)
    colmap = export_colmap(work / "synth" / "scene_0000", work / "colmap", points_per_view=POINTS_PER_VIEW,
                           seed=seed, point_noise_px=POINT_NOISE_PX, radial_distortion=radial_distortion)
    scene = work / "scene"
    return import_colmap(colmap.model, colmap.images, scene, ColmapImportConfig(undistort=bool(radial_distortion)))


def capture_scenes(root: Path, size: tuple[int, int], seeds: tuple[int, ...]) -> list[Path]:
    """One :func:`capture_scene` per scene seed at ``size`` (height, width), under ``root/seed_<seed>``; a capture
    imported by an earlier call is kept, one cut off half-way is made again from nothing. Returns the imported
    scene folders in seed order."""
    from ramvsnet.synth.scene_writer import is_scene_folder

    scenes = []
    for seed in seeds:
        work = Path(root) / f"seed_{seed}"
        scene = work / "scene"
        if not is_scene_folder(scene) or not (scene / "sfm").is_dir():
            shutil.rmtree(work, ignore_errors=True)
            scene = capture_scene(work, height=size[0], width=size[1], seed=seed)
        scenes.append(scene)
    return scenes


def sfm_scores(run: Path, scene: Path) -> dict[str, float | int]:
    """The run's depth at the scene's SfM points: views, points, coverage, abs_rel, median_rel, within_1pct,
    within_2pct (:class:`ramvsnet.evaluation.sfm_metrics.SfmDepthMetrics`).

    Raises:
        ValueError: the scene has no SfM points for the run's views.
    """
    return pooled_sfm_scores([(run, scene)])


def pooled_sfm_scores(pairs: Iterable[tuple[Path, Path]]) -> dict[str, float | int]:
    """:func:`sfm_scores` pooled over (run, scene) pairs, every point counted once.

    Raises:
        ValueError: the scenes have no SfM points for the runs' views.
    """
    pairs = list(pairs)
    metrics = sfm_depth_metrics([(RunFolder.open(run), load_scene_folder(scene)) for run, scene in pairs])
    if metrics is None:
        raise ValueError(f"{', '.join(str(scene) for _, scene in pairs)}: no SfM points for the views of their runs")
    return {name: getattr(metrics, name) for name in metrics.__dataclass_fields__}


def main(radial_distortion: float = 0.0) -> dict:
    from ramvsnet.pipeline import InferConfig, infer

    seconds: dict[str, float] = {}
    scores: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="bench-colmap-") as tmp:
        start = time.perf_counter()
        scene = capture_scene(Path(tmp), radial_distortion=radial_distortion)
        seconds["capture"] = round(time.perf_counter() - start, 1)
        for model in MODELS:  # one run per bundled model
            start = time.perf_counter()
            run = Path(tmp) / f"run_{model}"
            infer(scene, run, InferConfig(model=model, num_views=5, progress=False))
            seconds[f"infer_{model}"] = round(time.perf_counter() - start, 1)
            scores[model] = {k: round(v, 4) if isinstance(v, float) else v for k, v in sfm_scores(run, scene).items()}
    return {"scene": {"views": VIEWS, "size": list(SIZE), "seed": SEED, "rig": "orbit", "realistic": True,
                      "points_per_view": POINTS_PER_VIEW, "point_noise_px": POINT_NOISE_PX,
                      "radial_distortion": radial_distortion},
            "sfm": scores, "seconds": seconds}


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--radial-distortion", type=float, default=0.0, metavar="K",
                        help="SIMPLE_RADIAL k of the capture's lens, imported with --undistort (default 0: pinhole)")
    print(json.dumps(main(parser.parse_args().radial_distortion), indent=2))
