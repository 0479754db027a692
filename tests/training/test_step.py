from __future__ import annotations

import math

import torch

from ramvsnet.data.dataset import DatasetConfig, MVSDataset, collate_samples
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.training.distributed import DistributedContext
from ramvsnet.training.precision import resolve_precision
from ramvsnet.training.presets import build_model_config, get_preset
from ramvsnet.training.step import optimisation_step


def _setup(scene):
    preset = get_preset("tiny")
    torch.manual_seed(0)
    model = CascadeMVSNet(build_model_config("ramvsnet", preset)).train()
    dataset = MVSDataset([load_scene_folder(scene)], DatasetConfig(num_views=2, height=64, width=64, mode="train"))
    batch = collate_samples([dataset[0]])
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    return model, batch, optimizer, preset.train.loss


def _state(model):
    return {k: v.clone() for k, v in model.state_dict().items()}


def test_non_finite_loss_is_skipped_and_changes_nothing(tiny_scene):
    model, batch, optimizer, loss_config = _setup(tiny_scene)
    precision = resolve_precision("off", torch.device("cpu"))
    before = _state(model)
    batch.images[0, 1, :, :8, :8] = float("nan")  # a NaN pixel in a source view poisons the cost volume
    result = optimisation_step(model, optimizer, [batch], loss_config, True, precision, None, DistributedContext())
    assert result.skipped and "non-finite" in result.reason and math.isnan(result.loss)
    after = model.state_dict()
    for name, value in before.items():  # parameters and BatchNorm running statistics
        assert torch.equal(value, after[name]), name
    assert all(p.grad is None for p in model.parameters())
    assert not optimizer.state  # Adam never stepped


def test_finite_step_updates_and_reports_terms(tiny_scene):
    model, batch, optimizer, loss_config = _setup(tiny_scene)
    precision = resolve_precision("auto", torch.device("cpu"))
    assert precision.dtype is None  # CPU training is float32
    before = _state(model)
    off = optimisation_step(model, optimizer, [batch], loss_config, False, precision, None, DistributedContext())
    assert not off.skipped and off.distance is None and len(off.depth) == 3
    assert any(not torch.equal(before[k], v) for k, v in model.state_dict().items())
    on = optimisation_step(model, optimizer, [batch], loss_config, True, precision, None, DistributedContext())
    assert on.distance is not None and len(on.distance) == 3
    depth_total = sum(on.depth)
    assert on.loss > depth_total  # the distance term adds λ·Σ distance
    assert math.isclose(on.loss, depth_total + loss_config.distance_weight * sum(on.distance), rel_tol=1e-5)
