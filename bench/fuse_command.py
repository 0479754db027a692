"""``fuse_command_s_49x512x640``: the whole ``ramvsnet fuse`` command as a user waits for it (issue 15).

The sphere rig of ``bench.fuse`` (49 exact depth maps of 512×640, 10 source views each) is written as a run folder
with :func:`ramvsnet.write_run`, then ``ramvsnet fuse RUN --quiet`` runs as a subprocess, ``REPEATS`` times; the key
is the median wall time from start to exit (imports, loading the run, fusion, writing points.ply). The inner figures
are timed in this process on the same folder and named as inner: ``fuse_inner_load_s`` (reading and checking the 49
views), ``fuse_inner_fusion_s`` (:func:`ramvsnet.pointcloud.fusion.fuse_views` as the command runs it: the C
kernel where built) and ``fuse_inner_write_s`` (the binary PLY), plus ``fuse_inner_import_s`` (``python -c "import
ramvsnet.cli"`` and the fuse step's imports, in a subprocess). ``fuse_inner_fusion_torch_s`` times the torch path on
the same views, and ``ratio_fuse_inner_torch_over_native`` compares the two (absent, with the reason printed, where
the C kernel is not built).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPEATS = 3


def write_sphere_run(out: Path, num_views: int = 49, height: int = 512, width: int = 640) -> Path:
    """The sphere rig as a run folder: one stage of two planes bracketing each view's depths, weighted so that their
    expectation is the depth."""
    from bench.fuse import build_views
    from ramvsnet.inference.foreign_run import ForeignStage, ForeignView, write_run

    views = build_views(num_views, height, width)
    rng = np.random.default_rng(0)
    foreign = []
    for i in range(num_views):
        depth = views.depths[i]
        near, far = float(depth[depth > 0].min()) * 0.9, float(depth.max()) * 1.1
        planes = np.array([near, far], np.float32)
        far_share = np.clip((depth - near) / (far - near), 0, 1).astype(np.float32)  # expectation = depth
        prob = np.stack([1 - far_share, far_share])
        image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        foreign.append(ForeignView(view_id=i, image=image, intrinsics=views.intrinsics[i],
                                   extrinsics=views.extrinsics[i], depth=depth, confidence=views.confidences[i],
                                   stages=[ForeignStage(prob=prob, hypotheses=planes)],
                                   sources=[views.view_ids[j] for j in views.sources[i]], depth_range=(near, far)))
    write_run(out, foreign, model_name="sphere", overwrite=True)
    return out


def run() -> dict[str, float]:
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.pointcloud.fusion import FusionConfig, fuse_views
    from ramvsnet.pointcloud.ply import write_points
    from ramvsnet.pointcloud.run_views import load_run_views

    executable = Path(sys.executable).parent / "ramvsnet"
    with tempfile.TemporaryDirectory(prefix="ramvsnet-fuse-bench-") as tmp:
        run_dir = write_sphere_run(Path(tmp) / "run")
        walls = []
        for _ in range(REPEATS):
            start = time.perf_counter()
            subprocess.run([str(executable), "fuse", str(run_dir), "--quiet"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            walls.append(time.perf_counter() - start)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import ramvsnet.cli, ramvsnet.pipeline.fuse_step, "
                        "ramvsnet.pointcloud.fusion"], check=True)
        imports = time.perf_counter() - start
        start = time.perf_counter()
        views = load_run_views(RunFolder.open(run_dir))
        loaded = time.perf_counter()
        cloud = fuse_views(views, FusionConfig(num_sources=10))
        fused = time.perf_counter()
        write_points(Path(tmp) / "inner.ply", cloud.points, cloud.colors)
        written = time.perf_counter()
        from ramvsnet.pointcloud import native_fusion

        extra: dict[str, float] = {}
        if native_fusion.available():
            torch_start = time.perf_counter()
            fuse_views(views, FusionConfig(num_sources=10), native=False)
            torch_path = time.perf_counter() - torch_start
            extra = {"fuse_inner_fusion_torch_s": round(torch_path, 3),
                     "ratio_fuse_inner_torch_over_native": round(torch_path / (fused - loaded), 2)}
        else:
            print("fuse_inner_fusion_torch_s: not measured, the C consistency kernel is not built", file=sys.stderr)
    return {**extra,"fuse_command_s_49x512x640": round(statistics.median(walls), 3),
            "fuse_inner_import_s": round(imports, 3), "fuse_inner_load_s": round(loaded - start, 3),
            "fuse_inner_fusion_s": round(fused - loaded, 3), "fuse_inner_write_s": round(written - fused, 3),
            "fuse_command_points_49x512x640": float(len(cloud.points))}


if __name__ == "__main__":
    print(json.dumps(run()))
