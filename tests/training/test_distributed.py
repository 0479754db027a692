"""DDP on the CPU (gloo): 2 processes equal one process with gradient accumulation over the same micro-batches.

Why accumulation and not one batch of 2: BatchNorm normalises with the statistics of the batch it sees. Under DDP
each rank normalises its own micro-batch of 1, so the single-process reference must too: batch_size 1 with
grad_accumulation 2 takes the same two micro-batches (the data order gives rank r the micro-batch a single
process takes as its r-th, ramvsnet.training.data_order) and averages their gradients as DDP does. Parameters then
match to float tolerance (summation order differs). BatchNorm running statistics do not take part in the
training forward pass; DDP keeps rank 0's (broadcast at each forward and before each checkpoint), the single
process accumulates both micro-batches, so they are compared across ranks only.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import torch
from safetensors.torch import load_file

from ramvsnet.training.loop import TrainRequest, train
from ramvsnet.training.presets import build_model_config, get_preset
from tests.scene_factory import write_plane_scene

WORKER = Path(__file__).with_name("ddp_worker.py")
ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_two_process_ddp_matches_single_process_accumulation(tmp_path):
    scene = write_plane_scene(tmp_path / "plane", num_views=4, height=64, width=80)  # 4 items: 2 steps/epoch
    steps = 3  # crosses into epoch 1, where the distance term is on
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), str(WORKER), str(scene), str(out), str(steps)]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    rank0, rank1 = load_file(str(out / "rank0.safetensors")), load_file(str(out / "rank1.safetensors"))
    for name, value in rank0.items():
        assert torch.equal(value, rank1[name]), name  # parameters and (broadcast) buffers identical

    preset = get_preset("tiny")
    single = train(TrainRequest(config=replace(preset.train, batch_size=1, grad_accumulation=2),
                                model_config=build_model_config("ramvsnet", preset), data=[scene],
                                out=tmp_path / "single", max_steps=steps, progress=False, device="cpu"))
    assert single.step == steps
    initial = build_model_config("ramvsnet", preset)
    assert single.model.config == initial
    for name, param in single.model.named_parameters():
        torch.testing.assert_close(rank0[name], param.detach(), rtol=1e-4, atol=1e-5, msg=name)
