from __future__ import annotations

import pytest
import torch

import ramvsnet.training.checkpoint as checkpoint_module
from ramvsnet.errors import InputError
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.training.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from ramvsnet.training.presets import build_model_config, get_preset
from ramvsnet.training.seeding import capture_rng, restore_rng, seed_everything


def _checkpoint(step: int) -> Checkpoint:
    preset = get_preset("tiny")
    config = build_model_config("ramvsnet", preset)
    model = CascadeMVSNet(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    for p in model.parameters():
        p.grad = torch.ones_like(p)
    optimizer.step()
    return Checkpoint(preset.train, config, step=step, epoch=1, position=step - 3, model=model.state_dict(),
                      optimizer=optimizer.state_dict(), scaler=None, rng=capture_rng(), wall_s=1.5,
                      extra={"skipped": 0})


def test_round_trip_restores_everything(tmp_path):
    seed_everything(3)
    saved = _checkpoint(4)
    save_checkpoint(tmp_path / "c.safetensors", saved)
    import random

    import numpy as np
    expected = (random.random(), float(np.random.rand()), float(torch.rand(())))
    loaded = load_checkpoint(tmp_path / "c.safetensors")
    assert (loaded.step, loaded.epoch, loaded.position, loaded.train_config) == (4, 1, 1, saved.train_config)
    assert loaded.model_config == saved.model_config
    for k, v in saved.model.items():
        assert torch.equal(v, loaded.model[k])
    model = CascadeMVSNet(loaded.model_config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    optimizer.load_state_dict(loaded.optimizer)
    for index, state in saved.optimizer["state"].items():
        assert torch.equal(optimizer.state_dict()["state"][index]["exp_avg"], state["exp_avg"])
    restore_rng(loaded.rng)
    assert (random.random(), float(np.random.rand()), float(torch.rand(()))) == expected


def test_failure_while_writing_keeps_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.safetensors"
    save_checkpoint(path, _checkpoint(3))

    def crash(tensors, filename, metadata=None):
        with open(filename, "wb") as handle:
            handle.write(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint_module, "save_file", crash)
    with pytest.raises(OSError):
        save_checkpoint(path, _checkpoint(6))
    assert load_checkpoint(path).step == 3
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.safetensors"]  # no temp file left behind


def test_missing_and_corrupt_checkpoints_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_checkpoint(tmp_path / "none.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(InputError, match="not a readable checkpoint"):
        load_checkpoint(bad)
