"""The speed issue's yardstick, measured here: alibaba/cascade-stereo's own CasMVSNet against ours, in one run.

Issue 15 asks for a forward at least 5× faster than the reference CasMVSNet. Its 0.95 s target is that ratio on
the machine the issue was measured on (4.75 s there); on another CPU only the ratio measured on that CPU means
anything. This benchmark times the reference on the same inputs as ``bench.forward`` (512×640, N = 5, 48/32/8
planes), alternating with our ``casmvsnet`` in one process.

The reference is not part of this project and is not copied into it: point ``CASCADE_STEREO_DIR`` at a checkout
of https://github.com/alibaba/cascade-stereo (the folder that holds ``CasMVSNet/``). Without it every key of this
benchmark is left out, with the reason on stderr. Its ``CasMVSNet/models/module.py`` imports ``local_pcd`` from
the training scripts' ``utils.py``, which needs torchvision; the forward never calls it, so a stand-in ``utils``
module is registered while the reference's models are imported.

Method (the same as ``bench.forward``'s, so the two are comparable):

- Inputs: ``bench.forward.make_inputs()`` (random images, a 5-camera line rig at 425–935 mm). The reference gets
  them in its own layout: ``proj_matrices["stageK"]`` of (B, N, 2, 4, 4) with the extrinsic and the intrinsic
  scaled to the stage's 1/4, 1/2, 1 resolution, and ``depth_values`` of (B, 192) spanning the range, as its DTU
  loader gives (stage 1 samples 48 planes over that range).
- Both models random-initialised (seed 0), in eval mode, float32, under ``torch.inference_mode`` (the reference's
  ``test.py`` uses ``no_grad``; inference mode is never slower, so the ratio does not flatter us), allocator tuned
  as ``ramvsnet infer`` runs.
- Time: one warm-up forward each, then ``REPEATS`` alternating timed forwards each; the median per model.
- Peak memory: a fresh subprocess per model, VmHWM − VmRSS around one forward, median of ``MEMORY_REPEATS``.

Keys: ``forward_s_reference_casmvsnet_512x640_n5`` and ``forward_s_casmvsnet_vs_reference_512x640_n5`` (ours,
timed in this run), ``ratio_time_reference_over_casmvsnet`` (the speed-up: the issue asks ≥ 5),
``peak_mb_reference_casmvsnet_512x640_n5`` and ``ratio_mem_reference_over_casmvsnet``.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
import types
from pathlib import Path

import torch

from bench.forward import (
    HEIGHT,
    PLANES,
    VIEWS,
    WIDTH,
    build,
    forward_peak_mib,
    make_inputs,
    spawn_worker,
    worker_main,
)

REFERENCE_ENV = "CASCADE_STEREO_DIR"
REPEATS = 5
MEMORY_REPEATS = 3
#: Depth samples handed to the reference as ``depth_values`` (DTU's loader gives 192).
REFERENCE_DEPTH_SAMPLES = 192
_SUFFIX = f"{HEIGHT}x{WIDTH}_n{VIEWS}"
KEYS = (f"forward_s_reference_casmvsnet_{_SUFFIX}", f"forward_s_casmvsnet_vs_reference_{_SUFFIX}",
        "ratio_time_reference_over_casmvsnet", f"peak_mb_reference_casmvsnet_{_SUFFIX}",
        "ratio_mem_reference_over_casmvsnet")


def reference_root() -> Path | None:
    """The checkout's ``CasMVSNet`` folder, or None (with the reason on stderr) when it is not given or not there."""
    value = os.environ.get(REFERENCE_ENV)
    if not value:
        print(f"bench.reference_forward: {REFERENCE_ENV} is not set (a checkout of alibaba/cascade-stereo); "
              "its keys are left out", file=sys.stderr)
        return None
    root = Path(value).expanduser() / "CasMVSNet"
    if not (root / "models" / "cas_mvsnet.py").is_file():
        print(f"bench.reference_forward: {root / 'models' / 'cas_mvsnet.py'} not found ({REFERENCE_ENV}={value}); "
              "its keys are left out", file=sys.stderr)
        return None
    return root


def build_reference(root: Path) -> torch.nn.Module:
    """The reference CasMVSNet at ``PLANES``, random-initialised (seed 0), in eval mode."""
    stand_in = types.ModuleType("utils")
    stand_in.local_pcd = lambda *args, **kwargs: None  # a debugging helper of its training scripts; never called
    saved = {name: sys.modules.pop(name) for name in list(sys.modules)
             if name == "utils" or name == "models" or name.startswith("models.")}
    sys.modules["utils"] = stand_in
    sys.path.insert(0, str(root))
    try:
        from models.cas_mvsnet import CascadeMVSNet
    finally:  # its top-level names ("models", "utils") must not shadow anything else in this process
        sys.path.remove(str(root))
        for name in [n for n in sys.modules if n == "utils" or n == "models" or n.startswith("models.")]:
            del sys.modules[name]
        sys.modules.update(saved)
    torch.manual_seed(0)
    return CascadeMVSNet(ndepths=list(PLANES), depth_interals_ratio=[4, 2, 1], share_cr=False,
                         grad_method="detach", arch_mode="fpn", cr_base_chs=[8, 8, 8]).eval()


def reference_inputs() -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor]:
    """``make_inputs()`` in the reference's layout: images (B, N, 3, H, W), per-stage (B, N, 2, 4, 4), (B, 192)."""
    images, intrinsics, extrinsics, depth_min, depth_max = make_inputs()
    proj = {}
    for stage, scale in enumerate((0.25, 0.5, 1.0), start=1):
        mats = torch.zeros(*intrinsics.shape[:2], 2, 4, 4)
        mats[:, :, 0] = extrinsics
        mats[:, :, 1, :3, :3] = intrinsics
        mats[:, :, 1, :2, :] *= scale
        mats[:, :, 1, 3, 3] = 1.0
        proj[f"stage{stage}"] = mats
    steps = torch.linspace(0.0, 1.0, REFERENCE_DEPTH_SAMPLES)
    depth_values = depth_min[:, None] + (depth_max - depth_min)[:, None] * steps[None]
    return images, proj, depth_values


def _worker_time(root: Path) -> dict[str, float]:
    reference, ours = build_reference(root), build("casmvsnet")
    ref_inputs, our_inputs = reference_inputs(), make_inputs()
    runs = {"reference": lambda: reference(*ref_inputs), "ours": lambda: ours(*our_inputs)}
    times: dict[str, list[float]] = {name: [] for name in runs}
    with torch.inference_mode():
        depth = runs["reference"]()["depth"]  # warm-up, and a check that it ran on these inputs
        if not bool(((depth >= 400.0) & (depth <= 960.0)).float().mean() > 0.99):
            raise RuntimeError("the reference's depth is outside the inputs' depth range")
        runs["ours"]()
        for _ in range(REPEATS):
            for name, forward in runs.items():
                start = time.perf_counter()
                forward()
                times[name].append(time.perf_counter() - start)
    return {f"forward_s_reference_casmvsnet_{_SUFFIX}": statistics.median(times["reference"]),
            f"forward_s_casmvsnet_vs_reference_{_SUFFIX}": statistics.median(times["ours"])}


def _worker_memory(root: Path) -> dict[str, float]:
    reference = build_reference(root)
    inputs = reference_inputs()
    return {f"peak_mb_reference_casmvsnet_{_SUFFIX}": forward_peak_mib(lambda: reference(*inputs))}


def _spawn(*args: str) -> dict[str, float]:
    return spawn_worker("bench.reference_forward", *args)


def run() -> dict[str, float | None]:
    """The reference's and our forward time (s), the reference's peak memory (MiB) and the ratios; every key None
    (left out by ``bench.run``) where no checkout is given."""
    root = reference_root()
    if root is None:
        return dict.fromkeys(KEYS)
    from bench.forward import _spawn as spawn_ours

    results: dict[str, float | None] = {}
    results.update(_spawn("time", str(root)))
    key = f"peak_mb_reference_casmvsnet_{_SUFFIX}"
    results[key] = statistics.median(_spawn("memory", str(root))[key] for _ in range(MEMORY_REPEATS))
    ours_key = f"peak_mb_casmvsnet_{_SUFFIX}"
    ours_peak = statistics.median(spawn_ours("memory", "casmvsnet")[ours_key] for _ in range(MEMORY_REPEATS))
    results["ratio_time_reference_over_casmvsnet"] = (results[f"forward_s_reference_casmvsnet_{_SUFFIX}"]
                                                      / results[f"forward_s_casmvsnet_vs_reference_{_SUFFIX}"])
    results["ratio_mem_reference_over_casmvsnet"] = results[key] / ours_peak
    return results


def main(argv: list[str]) -> int:
    def worker(args: list[str]) -> dict[str, float]:
        return _worker_time(Path(args[1])) if args[0] == "time" else _worker_memory(Path(args[1]))

    return worker_main(argv, run, worker)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
