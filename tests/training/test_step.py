from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from ramvsnet.data.dataset import DatasetConfig, MVSDataset, collate_samples
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.supervision.losses import LossConfig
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
    return model, batch, optimizer, dataclasses.replace(preset.train.loss, distance_units="tanh")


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


@pytest.mark.filterwarnings("ignore:TF32 acceleration on top of oneDNN")  # torch.backends.mkldnn.flags' own note
def test_autocast_and_loss_scaling_path_on_cpu_kernels(tiny_scene):
    """The CUDA AMP code path (autocast + GradScaler), run on the CPU's kernels at a tiny volume size.

    ``resolve_precision`` never picks autocast for CPU training (bf16 Conv3d backward is unreliable on large volumes
    there), so the Precision is built by hand: bf16 autocast steps and updates; fp16 with a GradScaler steps, and a
    scale so large that the gradients overflow skips the update, reports it, and lowers the scale.

    The steps run on torch's reference kernels (oneDNN off): torch 2.13's oneDNN bf16 Conv3d weight gradient is not
    deterministic on the CPU and now and then returns garbage even at this size (one 16×16×3×3×3 U-Net conv's
    gradient at 1e23 to 1e37, in 9 of 44 steps with a 4-thread OpenMP pool; it failed this test once in a full
    ``make test``). The code under test, autocast, the scaler and the skip, is ours either way.
    """
    with torch.backends.mkldnn.flags(enabled=False):
        _autocast_and_loss_scaling_steps(tiny_scene)


def _autocast_and_loss_scaling_steps(tiny_scene):
    from ramvsnet.training.precision import Precision

    model, batch, optimizer, loss_config = _setup(tiny_scene)
    bf16 = Precision(torch.bfloat16, "cpu")
    before = _state(model)
    result = optimisation_step(model, optimizer, [batch], loss_config, True, bf16, None, DistributedContext())
    assert not result.skipped and math.isfinite(result.loss) and result.distance is not None
    assert any(not torch.equal(before[k], v) for k, v in model.state_dict().items())

    fp16 = Precision(torch.float16, "cpu")
    assert fp16.uses_scaler and fp16.name == "fp16"
    assert isinstance(fp16.scaler(), torch.amp.GradScaler)
    scaler = torch.amp.GradScaler("cpu", init_scale=1.0)  # the default 2**16 overflows an untrained net's fp16
    result = optimisation_step(model, optimizer, [batch], loss_config, True, fp16, scaler, DistributedContext())
    assert not result.skipped and math.isfinite(result.grad_norm)

    overflow = torch.amp.GradScaler("cpu", init_scale=3e38)
    params = {k: v.clone() for k, v in model.named_parameters()}
    result = optimisation_step(model, optimizer, [batch], loss_config, True, fp16, overflow, DistributedContext())
    assert result.skipped and "fp16 scale lowered" in result.reason
    assert overflow.get_scale() < 3e38
    assert all(torch.equal(params[k], v) for k, v in model.named_parameters())


def test_term_probe_reports_shares_and_trunk_gradients(tiny_scene):
    """probe=True: the distance share of the loss and both terms' gradient norms on the U-Net trunks."""
    model, batch, optimizer, _ = _setup(tiny_scene)
    loss_config = LossConfig(distance_weight=0.1, distance_units="scene")
    precision = resolve_precision("off", torch.device("cpu"))
    result = optimisation_step(model, optimizer, [batch], loss_config, True, precision, None, DistributedContext(),
                               probe=True)
    assert result.terms is not None
    assert 0.0 < result.terms.distance_share < 1.0
    assert result.terms.trunk_grad_depth > 0 and result.terms.trunk_grad_distance > 0
