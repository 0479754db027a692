"""Recording speed and size: ``ramvsnet record`` on a 4-view run at 256×320 with 48/32/8 planes saved.

Method:

- Run folder: the real pipeline. A plane scene from ``tests.scene_factory.write_plane_scene`` (4 views, 256×320,
  with GT depth and region masks), an untrained RA-MVSNet (``ModelConfig.ramvsnet(num_hypotheses=(48, 32, 8))``,
  seed 0) run by ``ramvsnet infer --save-volumes`` (float16 volumes: 48×64×80, 32×128×160 and 8×256×320 per view,
  probability and distance). A ``points.ply`` of every view's depth back-projected (4 × 81,920 points) stands in
  for ``ramvsnet fuse``'s output; no mesh.
- Timed: :func:`workbench.recording.record_run` on that folder (reading the run, recomputing the per-stage maps,
  logging, encoding and writing the .rrd), after one untimed warm-up; the figure is the median of ``REPEATS`` (3)
  runs divided by the number of views. Inference is not timed.
- Size: the .rrd's bytes / views, in MiB (2²⁰ bytes), float16 volumes (the default).

``python -m bench.record`` prints the JSON; ``run()`` returns the dict (``bench/run.py`` merges it).
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HEIGHT, WIDTH, VIEWS = 256, 320, 4
PLANES = (48, 32, 8)
REPEATS = 3


def _make_run(root: Path) -> Path:
    import torch

    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.models.cascade import CascadeMVSNet
    from ramvsnet.models.config import ModelConfig
    from ramvsnet.models.weights import save_weights
    from ramvsnet.pipeline import InferConfig, infer
    from ramvsnet.pointcloud.ply import write_points
    from tests.scene_factory import write_plane_scene

    torch.manual_seed(0)
    weights = save_weights(CascadeMVSNet(ModelConfig.ramvsnet(num_hypotheses=PLANES)), root / "w.safetensors", {})
    scene = write_plane_scene(root / "scene", num_views=VIEWS, height=HEIGHT, width=WIDTH, regions=True)
    run_dir = root / "run"
    infer(scene, run_dir, InferConfig(weights=weights, num_views=3, save_volumes=True, progress=False))
    run = RunFolder.open(run_dir)
    clouds = []
    for view in run.info().view_ids:
        depth, cam = run.read_depth(view), run.read_cam(view)
        v, u = np.indices(depth.shape, dtype=np.float64)
        rays = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3) @ np.linalg.inv(cam.intrinsic).T
        camera_points = rays * depth.reshape(-1, 1)
        rotation, translation = cam.extrinsic[:3, :3], cam.extrinsic[:3, 3]
        clouds.append((camera_points - translation) @ rotation)  # world = R^T (x_cam − t)
    write_points(run.points_path, np.concatenate(clouds))
    return run_dir


def run() -> dict[str, float]:
    """Seconds and MiB per recorded view (see the module docstring)."""
    from workbench.recording import record_run

    with tempfile.TemporaryDirectory(prefix="bench-record-") as tmp:
        root = Path(tmp)
        run_dir = _make_run(root)
        out = root / "run.rrd"
        record_run(run_dir, out)  # warm-up
        times = []
        for _ in range(REPEATS):
            start = time.perf_counter()
            summary = record_run(run_dir, out)
            times.append(time.perf_counter() - start)
        views = len(summary.view_ids)
        return {"record_s_per_view": statistics.median(times) / views,
                "rrd_mb_per_view": summary.size_bytes / 2**20 / views}


def main() -> int:
    print(json.dumps(run(), indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
