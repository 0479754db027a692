"""``ramvsnet mesh`` as a user waits for it: wall time and peak memory of the whole command (issue 11's mesh row).

The run is the one the SDF-mesh row of ``bench/RESULTS.md`` meshes: ``synth --scenes 1 --views 20 --height 256
--width 320 --seed 1234``, ``infer --save-volumes --views 5`` with the bundled ramvsnet weights, ``fuse``. Then
``ramvsnet mesh RUN --quiet`` runs as a fresh subprocess for each setting below, and each key is that process's own
wall time (start to exit) and peak resident set (``os.wait4``'s ``ru_maxrss``, taken by a small
interpreter that starts the command, see :data:`_MEASURE`):

* ``mesh_command_s_20x256x320`` / ``mesh_command_rss_mb_20x256x320``: the defaults (the 8M-voxel cap coarsens this
  scene's grid from the 1.72 mm hypothesis spacing to about 2.8 mm voxels), with the TSDF baseline;
* ``…_no_tsdf``: the same without the TSDF baseline (``--no-tsdf``), i.e. the distance mesh alone;
* ``…_fine`` and ``…_fine_no_tsdf``: ``--max-voxels 40000000``, the grid at the full hypothesis spacing (about
  33M voxels).

``mesh_estimate_mb_…`` is :func:`ramvsnet.pipeline.mesh_step.mesh_memory` for the same grid (taken from
:func:`~ramvsnet.pipeline.mesh_step.plan_mesh`, which the command itself runs), the figure the command checks
against the machine's memory, and ``ratio_mesh_rss_over_estimate_…`` the measured peak over it (≤ 1 means
the check is not optimistic). ``mesh_grid_voxels_…`` is the grid's voxel count. The machine's load matters: the
times are wall times of a process that shares the CPU with whatever else runs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.mesh_quality import fused_run

#: The mesh row's scene (``bench.mesh_quality``'s target scene).
MESH_ROW_SEED = 1234
SIZE = "20x256x320"
SETTINGS = {"": [], "_no_tsdf": ["--no-tsdf"], "_fine": ["--max-voxels", "40000000"],
            "_fine_no_tsdf": ["--max-voxels", "40000000", "--no-tsdf"]}


#: Runs argv[1:] and prints its peak RSS in KiB. Linux starts a child's ``ru_maxrss`` at the RSS of the process it
#: was forked from (exec keeps the larger of the two), so the command is started from this small interpreter, not
#: from the benchmark's own (large) process.
_MEASURE = ("import os, subprocess, sys; p = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL, "
            "stderr=subprocess.DEVNULL); _, status, usage = os.wait4(p.pid, 0); "
            "print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)")


def _timed(command: list[str]) -> tuple[float, float]:
    """(wall s, peak RSS MiB) of ``command`` run to its end in a fresh process (the wall time includes starting
    the small measuring interpreter, about 20 ms)."""
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-S", "-c", _MEASURE, *command], check=True, capture_output=True,
                         text=True).stdout.split()
    wall = time.perf_counter() - start
    code, max_rss_kib = int(out[0]), int(out[1])
    if code != 0:
        raise RuntimeError(f"{' '.join(command)} exited with {code}")
    return wall, max_rss_kib / 1024


def run(shared_work: Path | None = None) -> dict[str, float]:
    """The keys of the module docstring. ``shared_work``: a folder whose fused run of the mesh row's scene
    (:func:`bench.mesh_quality.fused_run`) may be reused and kept; None = a temporary one."""
    from ramvsnet.pipeline.mesh_step import MeshConfig, plan_mesh

    cli = str(Path(sys.executable).parent / "ramvsnet")
    results: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="ramvsnet-mesh-bench-") as tmp:
        run_dir = fused_run(MESH_ROW_SEED, Path(shared_work) if shared_work is not None else Path(tmp))
        for suffix, options in SETTINGS.items():
            wall, rss = _timed([cli, "mesh", str(run_dir), "--quiet", *options])
            max_voxels = int(options[1]) if options[:1] == ["--max-voxels"] else MeshConfig().max_voxels
            plan = plan_mesh(run_dir, MeshConfig(max_voxels=max_voxels, tsdf="--no-tsdf" not in options,
                                                 progress=False))
            grid, estimate = plan.grid, plan.memory_bytes / 2**20
            results[f"mesh_command_s_{SIZE}{suffix}"] = wall
            results[f"mesh_command_rss_mb_{SIZE}{suffix}"] = rss
            results[f"mesh_estimate_mb_{SIZE}{suffix}"] = estimate
            results[f"ratio_mesh_rss_over_estimate_{SIZE}{suffix}"] = rss / estimate
            results[f"mesh_grid_voxels_{SIZE}{suffix}"] = float(grid.count)
    return results


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
