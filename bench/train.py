"""Training throughput of the ``synthetic-cpu`` preset: optimiser steps per second on a small generated scene.

A 4-view plane scene (tests/scene_factory) at the preset's crop size (128×160), the preset's model and schedule;
two warm-up steps, then timed steps; float32 on the CPU with the process's default thread count. The distance term
is switched on (the costlier half of the schedule) so the figure is the sustained rate of late epochs.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from ramvsnet.data.dataset import DatasetConfig, MVSDataset, collate_samples
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.training.distributed import DistributedContext
from ramvsnet.training.precision import resolve_precision
from ramvsnet.training.presets import build_model_config, get_preset
from ramvsnet.training.step import optimisation_step


def run(timed_steps: int = 4, warmup_steps: int = 2) -> dict[str, float]:
    from tests.scene_factory import write_plane_scene

    preset = get_preset("synthetic-cpu")
    config = replace(preset.train)
    with tempfile.TemporaryDirectory() as tmp:
        scene = write_plane_scene(Path(tmp) / "scene", num_views=4, height=config.crop_height,
                                  width=config.crop_width)
        dataset = MVSDataset([load_scene_folder(scene)], DatasetConfig(
            num_views=config.num_views, height=config.crop_height, width=config.crop_width, mode="train"))
        batches = [collate_samples([dataset[i % len(dataset)]]) for i in range(timed_steps + warmup_steps)]
    torch.manual_seed(0)
    model = CascadeMVSNet(build_model_config("ramvsnet", preset)).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    precision = resolve_precision(config.amp, torch.device("cpu"))
    ctx = DistributedContext()
    for batch in batches[:warmup_steps]:
        optimisation_step(model, optimizer, [batch], config.loss, True, precision, None, ctx)
    start = time.perf_counter()
    for batch in batches[warmup_steps:]:
        optimisation_step(model, optimizer, [batch], config.loss, True, precision, None, ctx)
    elapsed = time.perf_counter() - start
    return {"train_it_per_s_synthetic_cpu": timed_steps / elapsed}


if __name__ == "__main__":
    print(run())
