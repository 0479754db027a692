"""Issue 11's SDF-mesh target: the mesh from the predicted distance against the TSDF baseline, in overall mm.

Each scene is one of the 20-view synthetic scenes that ``bench/RESULTS.md``'s SDF-mesh rows mesh, run as a user
runs it: ``synth --scenes 1 --views 20 --height 256 --width 320 --seed SEED``, ``infer --save-volumes --views 5``
with the bundled ramvsnet weights, ``fuse``, ``mesh`` (the defaults: the 8M-voxel cap, with the TSDF baseline) and
``eval``. Seed 1234 is the target's scene (the mesh row); seed 777 is a second scene, so a one-scene gap can be read
against another. For every seed SEED:

* ``mesh_quality_seed{SEED}_sdf_overall``: the distance mesh's overall distance to the GT (DTU protocol, the mean of
  accuracy and completeness, scene units = mm), with ``…_sdf_accuracy`` and ``…_sdf_completeness``;
* ``mesh_quality_seed{SEED}_tsdf_overall``: the same for the TSDF baseline, with its accuracy and completeness;
* ``mesh_quality_seed{SEED}_fused_overall``: the fused point cloud's overall, the input both meshes start from;
* ``mesh_quality_seed{SEED}_gap``: SDF overall − TSDF overall (≤ 0 meets the target).

About 45 s a scene on two cores.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

SEEDS = (1234, 777)
VIEWS, HEIGHT, WIDTH, NUM_VIEWS = 20, 256, 320, 5


def mesh_metrics(metrics: dict, seed: int) -> dict[str, float]:
    """The keys of one scene from its run's ``eval`` output (``metrics.json``)."""
    prefix = f"mesh_quality_seed{seed}"
    results = {f"{prefix}_fused_overall": float(metrics["points_dtu"]["overall"])}
    for name, block in (("sdf", "mesh"), ("tsdf", "mesh_tsdf")):
        for key in ("accuracy", "completeness", "overall"):
            results[f"{prefix}_{name}_{key}"] = float(metrics[block][key])
    results[f"{prefix}_gap"] = results[f"{prefix}_sdf_overall"] - results[f"{prefix}_tsdf_overall"]
    return results


def fused_run_commands(seed: int, scenes: Path, run_dir: Path, weights: Path | None = None) -> list[list[str]]:
    """The ``ramvsnet`` argument lists that make one mesh-row scene under ``scenes``, run it into ``run_dir`` with
    its volumes and fuse it (``weights``: None for the bundled RA-MVSNet file); ``bench.mesh_command`` meshes the
    same run."""
    chosen = [] if weights is None else ["--weights", str(weights)]
    return [["synth", str(scenes), "--scenes", "1", "--views", str(VIEWS), "--height", str(HEIGHT), "--width",
             str(WIDTH), "--seed", str(seed), "--quiet"],
            ["infer", str(scenes / "scene_0000"), "--out", str(run_dir), "--save-volumes", "--views",
             str(NUM_VIEWS), *chosen, "--quiet"],
            ["fuse", str(run_dir), "--quiet"]]


def scene_commands(seed: int, scenes: Path, run_dir: Path, weights: Path | None = None) -> list[list[str]]:
    """:func:`fused_run_commands`, then :func:`mesh_eval_commands` on the run."""
    return [*fused_run_commands(seed, scenes, run_dir, weights), *mesh_eval_commands(run_dir)]


def mesh_eval_commands(run_dir: Path) -> list[list[str]]:
    """``mesh`` (the defaults, with the TSDF baseline) and ``eval`` on a fused run."""
    return [["mesh", str(run_dir), "--quiet"], ["eval", str(run_dir), "--quiet"]]


#: Written into a fused run's folder once ``fuse`` has finished, so a half-made folder is never reused.
FUSED_MARK = "fused.done"


def _ramvsnet(command: list[str], seed: int) -> None:
    """Runs ``ramvsnet COMMAND``; a failure raises naming the subcommand, the seed and stderr's last line."""
    cli = str(Path(sys.executable).parent / "ramvsnet")
    done = subprocess.run([cli, *command], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        last = done.stderr.strip().splitlines()[-1:] or ["(no message)"]
        raise RuntimeError(f"ramvsnet {command[0]} (seed {seed}) exited with {done.returncode}: {last[0]}")


def fused_run(seed: int, work: Path, weights: Path | None = None) -> Path:
    """The fused run of one mesh-row scene (:func:`fused_run_commands`) under ``work``, made on the first call and
    returned as it is by later calls with the same folder, seed and weights (``bench.run`` hands ``bench.mesh_command``
    and this module one folder, so the seed-1234 scene is rendered and inferred once)."""
    from ramvsnet.io.digest import sha256_of

    tag = "bundled" if weights is None else sha256_of(weights)[:16]
    root = Path(work) / f"mesh_seed{seed}_{tag}"
    run_dir = root / "run"
    if (root / FUSED_MARK).is_file():
        return run_dir
    shutil.rmtree(root, ignore_errors=True)
    for command in fused_run_commands(seed, root / "scenes", run_dir, weights):
        _ramvsnet(command, seed)
    (root / FUSED_MARK).write_text("")
    return run_dir


def run(seeds: Sequence[int] = SEEDS, weights: Path | None = None,
        shared_work: Path | None = None) -> dict[str, float]:
    """Every seed's keys (module docstring). ``shared_work``: a folder whose fused runs (:func:`fused_run`) may be
    reused and kept; None = a temporary one."""
    results: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="ramvsnet-mesh-quality-") as tmp:
        work = Path(shared_work) if shared_work is not None else Path(tmp)
        for seed in seeds:
            run_dir = fused_run(seed, work, weights)
            for command in mesh_eval_commands(run_dir):
                _ramvsnet(command, seed)
            results.update(mesh_metrics(json.loads((run_dir / "metrics.json").read_text()), seed))
    return results


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
