"""Run by tests/training/test_distributed.py under ``python -m torch.distributed.run``: trains the tiny preset and
writes this rank's final parameters to ``OUT/rank{RANK}.safetensors``.

Usage: ddp_worker.py SCENE OUT MAX_STEPS
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import torch
from safetensors.torch import save_file

from ramvsnet.training.loop import TrainRequest, train
from ramvsnet.training.presets import build_model_config, get_preset


def main() -> None:
    scene, out, max_steps = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(1)
    preset = get_preset("tiny")
    config = replace(preset.train, batch_size=1, grad_accumulation=1)
    result = train(TrainRequest(config=config, model_config=build_model_config("ramvsnet", preset), data=[scene],
                                out=out, max_steps=max_steps, progress=False, device="cpu"))
    rank = int(os.environ.get("RANK", "0"))
    tensors = {k: v.detach().contiguous() for k, v in result.model.state_dict().items()}
    save_file(tensors, str(out / f"rank{rank}.safetensors"))


if __name__ == "__main__":
    main()
