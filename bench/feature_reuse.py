"""``infer`` with each view's features computed once against once per forward (issue 15).

Method: one DTU-like scene (``synth --rig dtu --realistic``, :data:`VIEWS` views of 512×640, seed 9400), then the
whole ``ramvsnet infer SCENE --model casmvsnet --planes 48,32,8`` (N = 5, the issue's forward setting) as a
subprocess, alternating the shipped runner ("reuse") with one whose feature cache hands nothing back, so that
every forward computes its own features ("per_forward"), :data:`REPEATS` times each. Keys (medians):

- ``infer_reuse_command_s_per_view_512x640`` / ``infer_per_forward_command_s_per_view_512x640``: wall time of the
  whole command from start to exit over the views;
- ``infer_reuse_inner_forward_s_per_view_512x640`` / ``infer_per_forward_inner_forward_s_per_view_512x640``: the
  network's time per view from run.json (features included), an inner figure;
- ``infer_reuse_peak_rss_mb_512x640`` / ``infer_per_forward_peak_rss_mb_512x640``: the command's peak RSS (its
  own VmHWM: ``ru_maxrss`` would also hold the peak of the process it was started from);
- ``ratio_infer_reuse_over_per_forward_command`` and ``ratio_infer_reuse_over_per_forward_peak_rss``;
- ``infer_reuse_feature_maps_per_reference``: feature maps computed per reference by the order and eviction
  ``infer`` uses on this scene's pair.txt (``ramvsnet/inference/feature_reuse.py``; 5 without reuse).

``python -m bench.feature_reuse`` prints the JSON; ``run()`` returns it (``bench/run.py`` merges it).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

VIEWS = 20
HEIGHT, WIDTH = 512, 640
NUM_VIEWS = 5
REPEATS = 3

#: The child: one whole ``infer`` in this interpreter, then its wall time and peak RSS as one JSON line.
_CHILD = """
import json, resource, sys, time
start = time.perf_counter()
from ramvsnet.cli import main
from ramvsnet.inference import runner
if sys.argv[1] == "per_forward":
    runner._FeatureCache.get = lambda self, ids, step, plan, device: None
rc = main(["infer", sys.argv[2], "--out", sys.argv[3], "--model", "casmvsnet", "--planes", "48,32,8",
           "--views", sys.argv[4], "--quiet"])
wall = time.perf_counter() - start
# VmHWM is this process's own peak (its memory map is new at exec); ru_maxrss also keeps the peak of the process
# it was started from, which is the whole bench.run when this runs after in-process benchmarks
try:
    status = open("/proc/self/status").read().splitlines()
    peak_mb = next(int(line.split()[1]) for line in status if line.startswith("VmHWM:")) / 1024
except (OSError, StopIteration):
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"rc": rc, "wall_s": wall, "peak_rss_mb": peak_mb}))
"""


def feature_maps_per_reference(scene: Path, num_views: int = NUM_VIEWS) -> float:
    """Feature maps ``infer`` computes per reference on ``scene`` (its order, its eviction, its capacity)."""
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.inference.feature_reuse import cache_capacity, feature_maps_computed, reference_order

    folder = load_scene_folder(scene)
    view_sets = {r: [r, *[s for s, _ in folder.pairs[r]][: num_views - 1]] for r in folder.view_ids}
    order = reference_order(view_sets, folder.view_ids)
    return feature_maps_computed([view_sets[r] for r in order], cache_capacity(num_views)) / len(order)


def _one(mode: str, scene: Path, out: Path, views: int) -> dict[str, float]:
    done = subprocess.run([sys.executable, "-c", _CHILD, mode, str(scene), str(out), str(NUM_VIEWS)],
                          check=True, capture_output=True, text=True)
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    if figures["rc"] != 0:
        raise RuntimeError(f"infer ({mode}) exited {figures['rc']}: {done.stderr.strip()}")
    info = json.loads((out / "run.json").read_text())
    return {"command_s_per_view": figures["wall_s"] / views, "peak_rss_mb": figures["peak_rss_mb"],
            "inner_forward_s_per_view": info["timings_s"]["forward_s_per_view"]}


def run(views: int = VIEWS, height: int = HEIGHT, width: int = WIDTH, repeats: int = REPEATS) -> dict[str, float]:
    from ramvsnet.synth.config import SynthConfig
    from ramvsnet.synth.scene_writer import generate_scenes

    size = f"{height}x{width}"
    with tempfile.TemporaryDirectory(prefix="ramvsnet-feature-reuse-") as tmp:
        root = Path(tmp)
        config = SynthConfig(views=views, height=height, width=width, seed=9400, lightings=1, rig="dtu",
                             photometric=True, shadows=True)
        scene = generate_scenes(root / "scenes", config, 1)[0]
        figures: dict[str, list[dict[str, float]]] = {"reuse": [], "per_forward": []}
        for i in range(repeats):
            for mode in figures:
                figures[mode].append(_one(mode, scene, root / f"{mode}{i}", views))
        out: dict[str, float] = {}
        for mode, runs in figures.items():
            out[f"infer_{mode}_command_s_per_view_{size}"] = statistics.median(r["command_s_per_view"] for r in runs)
            out[f"infer_{mode}_inner_forward_s_per_view_{size}"] = statistics.median(
                r["inner_forward_s_per_view"] for r in runs)
            out[f"infer_{mode}_peak_rss_mb_{size}"] = statistics.median(r["peak_rss_mb"] for r in runs)
        out["ratio_infer_reuse_over_per_forward_command"] = (out[f"infer_reuse_command_s_per_view_{size}"]
                                                             / out[f"infer_per_forward_command_s_per_view_{size}"])
        out["ratio_infer_reuse_over_per_forward_peak_rss"] = (out[f"infer_reuse_peak_rss_mb_{size}"]
                                                              / out[f"infer_per_forward_peak_rss_mb_{size}"])
        out["infer_reuse_feature_maps_per_reference"] = feature_maps_per_reference(scene)
    return out


def main() -> int:
    print(json.dumps(run(), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
