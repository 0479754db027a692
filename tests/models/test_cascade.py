"""The cascade: shapes for any N and non-square sizes, ablation switches, fusion, gradients, precision."""

from __future__ import annotations

import contextlib
from dataclasses import replace

import pytest
import torch

import ramvsnet.models.cascade as cascade
from ramvsnet.errors import InputError
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.fusion import theta_fusion
from tests.models.helpers import TINY_HYPOTHESES, plane_batch, tiny_config


def _check_shapes(out, b, h, w, distance: bool):
    assert len(out.stages) == 3
    for s, (stage, stride) in enumerate(zip(out.stages, (4, 2, 1))):
        hs, ws, d = h // stride, w // stride, TINY_HYPOTHESES[s]
        assert stage.stage == s + 1
        assert stage.depth.shape == stage.depth_expectation.shape == stage.confidence.shape == (b, hs, ws)
        assert stage.prob_volume.shape == stage.hypotheses.shape == (b, d, hs, ws)
        assert stage.interval.shape == (b,)
        torch.testing.assert_close(stage.prob_volume.sum(1), torch.ones(b, hs, ws))
        assert bool((stage.confidence >= 0).all()) and bool((stage.confidence <= 1).all())
        assert bool(torch.isfinite(stage.depth).all())
        if distance:
            assert stage.distance_volume.shape == (b, d, hs, ws)
            assert bool((stage.distance_volume.abs() <= 1).all())
        else:
            assert stage.distance_volume is None
    assert out.final is out.stages[-1]


@pytest.mark.parametrize("views", [2, 3, 5])
def test_any_number_of_views_and_non_square(views):
    torch.manual_seed(0)
    batch = plane_batch(views=views, height=64, width=96)
    model = CascadeMVSNet(tiny_config()).eval()
    with torch.inference_mode():
        out = model.forward_batch(batch)
    _check_shapes(out, 1, 64, 96, distance=True)


def test_casmvsnet_has_no_distance_volume_and_batch_of_two():
    batch = plane_batch(views=3, height=32, width=64, batch=2)
    model = CascadeMVSNet(tiny_config(ModelConfig.casmvsnet()))
    assert model.distance_heads is None
    out = model.forward_batch(batch)  # training mode, with autograd
    _check_shapes(out, 2, 32, 64, distance=False)


ABLATIONS = {
    "baseline": ModelConfig.casmvsnet(),
    "two_branch_no_fusion": replace(ModelConfig.ramvsnet(), fusion=False),
    "two_branch_fusion": ModelConfig.ramvsnet(),
    "two_branch_fusion_rfp": replace(ModelConfig.ramvsnet(), rfp=True),
    "baseline_adaptive": replace(ModelConfig.casmvsnet(), aggregation="adaptive"),
    "ramvsnet_variance": replace(ModelConfig.ramvsnet(), aggregation="variance"),
    "ramvsnet_separate_distance": replace(ModelConfig.ramvsnet(), distance_network="separate"),
    "casmvsnet_adaptive": replace(ModelConfig.casmvsnet(), aggregation="adaptive"),
}


@pytest.mark.parametrize("name", sorted(ABLATIONS))
def test_every_ablation_switch_builds_and_runs(name):
    config = tiny_config(ABLATIONS[name])
    model = CascadeMVSNet(config).eval()
    with torch.inference_mode():
        out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    _check_shapes(out, 1, 32, 32, distance=config.distance_branch)


def test_inference_depth_is_theta_fusion_of_stored_volumes_and_theta_one_is_expectation():
    torch.manual_seed(1)
    batch = plane_batch(views=3, height=32, width=64)
    model = CascadeMVSNet(tiny_config()).eval()
    with torch.inference_mode():
        fused = model.forward_batch(batch)
        plain = model.forward_batch(batch, theta=1.0)
    for stage in fused.stages:  # the run-folder contract: depth = fusion of the stored P, S, hypotheses
        expect = theta_fusion(stage.prob_volume, stage.distance_volume, stage.hypotheses, 0.1)
        torch.testing.assert_close(stage.depth, expect)
    for stage in plain.stages:
        assert torch.equal(stage.depth, stage.depth_expectation)


def test_training_mode_uses_the_plain_expectation():
    model = CascadeMVSNet(tiny_config())
    out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    for stage in out.stages:
        assert torch.equal(stage.depth, stage.depth_expectation)


def test_stage_hypotheses_follow_the_cascade():
    batch = plane_batch(views=2, height=32, width=64)
    model = CascadeMVSNet(tiny_config()).eval()
    with torch.inference_mode():
        out = model.forward_batch(batch)
    dmin, dmax = float(batch.depth_min), float(batch.depth_max)
    first = out.stages[0].hypotheses
    assert float(first[:, 0].min()) == pytest.approx(dmin) and float(first[:, -1].max()) == pytest.approx(dmax)
    base = (dmax - dmin) / ((TINY_HYPOTHESES[0] - 1) * 4.0)
    for stage, ratio in zip(out.stages, (4.0, 2.0, 1.0)):
        assert float(stage.interval) == pytest.approx(ratio * base)
        hyp = stage.hypotheses
        assert bool((hyp >= dmin - 1e-3).all()) and bool((hyp <= dmax + 1e-3).all())
        assert bool((stage.depth >= hyp.amin(1) - 1e-3).all()) and bool((stage.depth <= hyp.amax(1) + 1e-3).all())
    # Stage 2 planes are spaced ratio_2 × base and centred on stage 1's upsampled depth (away from range ends).
    spacing = out.stages[1].hypotheses.diff(dim=1)
    inside = (spacing > 0).all(1)
    torch.testing.assert_close(spacing[:, :, inside[0]], torch.full_like(spacing[:, :, inside[0]], 2.0 * base))


def test_gradients_reach_both_heads_and_the_fpn():
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config())
    batch = plane_batch(views=3, height=32, width=64)
    out = model.forward_batch(batch)
    loss = sum((s.depth - 600.0).abs().mean() + s.distance_volume.abs().mean() for s in out.stages)
    loss.backward()
    groups = {
        "fpn": model.features.encoder.level0[0][0].weight,
        "aggregation": model.aggregations[0].project.weight,
        "unet": model.regularizations[0].conv0[0].weight,
        "aggregation_conv": model.aggregations[2].weight_conv.weight,
        "prob_head": model.prob_heads[2].conv.weight,
        "distance_head": model.distance_heads[2].conv.weight,
    }
    for name, param in groups.items():
        assert param.grad is not None and float(param.grad.abs().sum()) > 0, name


def test_bf16_inference_stays_close_to_fp32():
    torch.manual_seed(0)
    batch = plane_batch(views=3, height=64, width=96)
    model = CascadeMVSNet(tiny_config()).eval()
    with torch.inference_mode():
        model.inference_precision = "fp32"
        ref = model.forward_batch(batch)
        model.inference_precision = "bf16"
        low = model.forward_batch(batch)
    for a, b in zip(ref.stages, low.stages):
        torch.testing.assert_close(b.prob_volume, a.prob_volume, atol=0.02, rtol=0)
        diff = (b.depth_expectation - a.depth_expectation).abs()
        assert float(diff.mean()) < 0.05 * float(a.interval)  # well under one hypothesis spacing


@pytest.mark.parametrize("change, field", [
    (dict(height=48), "images"),
    (dict(views=1), "images"),
])
def test_bad_inputs_raise_input_error(change, field):
    batch = plane_batch(**{**dict(views=2, height=32, width=32), **change})
    model = CascadeMVSNet(tiny_config()).eval()
    with pytest.raises(InputError) as info, torch.inference_mode():
        model.forward_batch(batch)
    assert info.value.field == field


def test_bad_depth_range_and_theta_raise_input_error():
    batch = plane_batch(views=2, height=32, width=32)
    model = CascadeMVSNet(tiny_config()).eval()
    with pytest.raises(InputError), torch.inference_mode():
        model(batch.images, batch.intrinsics, batch.extrinsics, batch.depth_max, batch.depth_min)
    with pytest.raises(InputError), torch.inference_mode():
        model.forward_batch(batch, theta=0.0)
    with pytest.raises(InputError), torch.inference_mode():
        model(batch.images, batch.intrinsics[:, :1], batch.extrinsics, batch.depth_min, batch.depth_max)


def test_fusion_in_training_switch_fuses_in_train_mode():
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config(fusion_in_training=True, theta=0.5, fusion_stages="all"))
    out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    for stage in out.stages:
        expect = theta_fusion(stage.prob_volume, stage.distance_volume, stage.hypotheses, 0.5)
        torch.testing.assert_close(stage.depth, expect)
        assert stage.depth.requires_grad


@pytest.mark.parametrize("stages", ["all", "last"])
def test_fusion_stages_all_or_last(stages: str):
    """``fusion_stages="last"`` fuses the final stage only; earlier stages keep the plain expectation."""
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config(theta=0.3, fusion_stages=stages)).eval()
    def near_planes_pass(module, inputs, output):  # S rises along D: only the nearest planes pass θ
        ramp = torch.linspace(-0.25, 0.95, output.shape[1], dtype=output.dtype)
        return ramp[None, :, None, None].expand_as(output).clone()

    for head in model.distance_heads:
        head.register_forward_hook(near_planes_pass)
    with torch.inference_mode():
        out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    for index, stage in enumerate(out.stages):
        fused = theta_fusion(stage.prob_volume, stage.distance_volume, stage.hypotheses, 0.3)
        fuses = stages == "all" or index == 2
        torch.testing.assert_close(stage.depth, fused if fuses else stage.depth_expectation)
        if not fuses:
            assert not torch.allclose(stage.depth, fused)  # θ = 0.3 does change this stage when it fuses
    with pytest.raises(InputError, match="fusion_stages"):
        tiny_config(fusion_stages="first")


@pytest.mark.parametrize("preset", ["ramvsnet", "casmvsnet"])
def test_chunked_opencv_inference_matches_the_exact_path(preset: str) -> None:
    """Inference builds the cost a few planes at a time with OpenCV's sampler; with the exact sampler and in
    float32 the chunked cost equals the one-shot cost of training mode, and the fast default stays close."""
    from ramvsnet.models import cascade as cascade_module

    torch.manual_seed(0)
    config = getattr(ModelConfig, preset)(num_hypotheses=(8, 4, 4))
    model = CascadeMVSNet(config).eval()
    model.inference_precision = "fp32"
    gen = torch.Generator().manual_seed(1)
    images = torch.rand(1, 3, 3, 64, 96, generator=gen)
    k = torch.tensor([[80.0, 0.0, 47.5], [0.0, 80.0, 31.5], [0.0, 0.0, 1.0]]).expand(1, 3, 3, 3).clone()
    e = torch.eye(4).expand(1, 3, 4, 4).clone()
    e[0, 1, 0, 3], e[0, 2, 0, 3] = 20.0, -20.0
    args = (images, k, e, torch.tensor([400.0]), torch.tensor([800.0]))
    with torch.no_grad():  # autograd off but not inference mode: the exact one-shot path is reachable below
        model.warp_sampler = "torch"
        chunk_before = cascade_module.COST_CHUNK_ELEMENTS
        try:
            cascade_module.COST_CHUNK_ELEMENTS = 1  # one plane per chunk
            chunked = model(*args)
        finally:
            cascade_module.COST_CHUNK_ELEMENTS = chunk_before
        with torch.enable_grad():
            one_shot = model(*args)
        model.warp_sampler = "auto"
        fast = model(*args)
    for a, b in zip(chunked.stages, one_shot.stages):
        torch.testing.assert_close(a.prob_volume, b.prob_volume.detach(), atol=1e-5, rtol=1e-4)
    spacing = float(fast.final.interval)
    assert (fast.final.depth_expectation - one_shot.final.depth_expectation.detach()).abs().median() < 0.05 * spacing


def _hook_distance(model, ramp_low: float, ramp_high: float) -> None:
    def ramp(module, inputs, output):  # S rises along D: only the nearest planes pass a small θ
        values = torch.linspace(ramp_low, ramp_high, output.shape[1], dtype=output.dtype)
        return values[None, :, None, None].expand_as(output).clone()

    for head in model.distance_heads:
        head.register_forward_hook(ramp)


def test_fusion_fallback_drop_leaves_no_depth_and_zero_confidence_at_the_last_stage_only():
    """Algorithm 1 read literally: where no plane passes θ, the final depth is 0 (no depth), confidence 0;
    earlier stages fall back to all planes so the next stage still has a centre."""
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config(theta=0.1, fusion_fallback="drop", fusion_stages="all")).eval()
    _hook_distance(model, 0.5, 0.9)  # no plane ever passes θ = 0.1
    with torch.inference_mode():
        out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    for stage in out.stages[:2]:
        torch.testing.assert_close(stage.depth, stage.depth_expectation)
        assert not bool(stage.dropped.any())
    final = out.final
    assert bool(final.dropped.all())
    assert bool((final.depth == 0).all()) and bool((final.confidence == 0).all())
    assert bool((final.kept_mass == 0).all())


def test_guarded_fusion_falls_back_where_the_kept_mass_is_below_epsilon():
    torch.manual_seed(0)
    config = tiny_config(theta=0.3, fusion_min_kept_mass=1.0 - 1e-6)  # almost any pixel falls back
    model = CascadeMVSNet(config).eval()
    _hook_distance(model, -0.25, 0.95)
    with torch.inference_mode():
        out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    final = out.final
    assert bool((final.kept_mass < 1.0 - 1e-6).all())
    torch.testing.assert_close(final.depth, final.depth_expectation)


def test_kept_mass_is_the_probability_of_the_kept_planes():
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config(theta=0.3, fusion_stages="all")).eval()
    _hook_distance(model, -0.25, 0.95)
    with torch.inference_mode():
        out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    for stage in out.stages:
        kept = (stage.distance_volume.abs() <= 0.3).float()
        torch.testing.assert_close(stage.kept_mass, (stage.prob_volume * kept).sum(1))


def test_separate_distance_network_owns_its_weights_and_trains():
    """distance_network="separate": S comes from its own 3D CNN on the cost volume, not from a trunk head."""
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config(distance_network="separate")).train()
    assert model.distance_heads is None and model.distance_networks is not None
    out = model.forward_batch(plane_batch(views=2, height=32, width=32))
    sum(stage.distance_volume.sum() for stage in out.stages).backward()
    grads = [p.grad for p in model.distance_networks.parameters()]
    assert all(g is not None and bool(torch.isfinite(g).all()) for g in grads)
    assert any(float(g.abs().sum()) > 0 for g in grads)
    assert all(p.grad is None or float(p.grad.abs().sum()) == 0 for p in model.prob_heads.parameters())


def test_new_config_fields_are_validated():
    for field, value in (("fusion_fallback", "none"), ("distance_network", "deep"),
                         ("fusion_min_kept_mass", 1.5), ("sdf_scale_planes", 0.0)):
        with pytest.raises(InputError, match=field):
            tiny_config(**{field: value})
    config = tiny_config(fusion_fallback="drop", distance_network="separate", sdf_scale_planes=4.0)
    assert ModelConfig.from_json(config.to_json()) == config


@pytest.mark.parametrize("preset", ["ramvsnet", "casmvsnet"])
def test_precomputed_view_features_give_the_same_forward(preset: str) -> None:
    """``infer`` computes each view's features once and passes them to every forward it takes part in: the
    forward must be the one that computes them itself, on the fast path and the reference path."""
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config(getattr(ModelConfig, preset)())).eval()
    batch = plane_batch(views=3, height=64, width=96)
    args = (batch.images, batch.intrinsics, batch.extrinsics, batch.depth_min, batch.depth_max)
    for grad in (False, True):  # fast path (inference), reference path (autograd on)
        with torch.set_grad_enabled(grad):
            plan = model.execution_plan("cpu")
            features = [model.view_features(batch.images[:, v], plan) for v in range(3)]
            given = model(*args, plan=plan, features=features)
            computed = model(*args, plan=plan)
        for a, b in zip(given.stages, computed.stages):
            assert torch.equal(a.depth, b.depth) and torch.equal(a.prob_volume, b.prob_volume)
    with pytest.raises(InputError, match="features"):
        model(*args, features=features[:2])
    with torch.no_grad(), pytest.raises(InputError, match="features"):
        model(*args, features=[(f[0][:, :4], f[1], f[2]) for f in features])


def test_the_feature_pass_maps_large_blocks_only_without_autograd(monkeypatch):
    """``view_features`` runs under ``large_blocks_mapped`` on the CPU at inference (so its kept maps leave no holes
    in the tuned heap), and not while training, where its activations are kept for the backward pass."""
    scopes: list[bool] = []

    @contextlib.contextmanager
    def recording():
        scopes.append(torch.is_grad_enabled())
        yield

    monkeypatch.setattr(cascade, "large_blocks_mapped", recording)
    batch = plane_batch(views=2, height=32, width=32)
    model = CascadeMVSNet(tiny_config())
    model.forward_batch(batch)
    assert scopes == []
    with torch.inference_mode():
        model.eval().forward_batch(batch)
    assert scopes == [False, False]
