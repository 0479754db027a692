"""The two execution paths of the cascade (``ramvsnet.models.execution``): which one a forward picks, what each
does to layouts and dtypes, and that one network gives the same answer through both.

Tolerances (documented in ``execution.py``; measured on this small sharpened network in brackets, Xeon with AMX):
float32 with the torch sampler, chunked (down to one plane per chunk) vs whole-stage: probabilities within 5e-5,
float32 round-off [1.5e-5 on a 2-core EPYC: both heads run as one two-channel conv at inference]. OpenCV's remap
(1/32-pixel weights), float32: mean |Δ depth| under 5 % of a plane spacing at every stage [≤ 0.6 %]. bf16
autocast: probabilities within 0.1 [0.08] and mean |Δ depth| under 5 % of a plane spacing at every stage [≤ 0.9 %].
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from torch import nn

from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.cost_volume import build_aggregation
from ramvsnet.models.execution import ExecutionPlan, bf16_supported, choose_plan
from ramvsnet.models.outputs import MVSOutput
from tests.models.helpers import plane_batch


def _model(preset: str) -> CascadeMVSNet:
    """A small random network, sharpened so that its probabilities are far from uniform (at random init they are
    1/D to 1e-6, where any two paths agree): max P ≈ 0.16 / 0.56 / 0.99 at stages 1 / 2 / 3."""
    torch.manual_seed(0)
    model = CascadeMVSNet(getattr(ModelConfig, preset)(num_hypotheses=(8, 4, 4))).eval()
    gains = ((model.features, 2.5), (model.regularizations, 1.5), (model.prob_heads, 5.0),
             (model.distance_heads, 5.0))
    with torch.no_grad():
        for part, gain in gains:
            for module in part.modules() if part is not None else ():
                if isinstance(module, (nn.Conv2d, nn.Conv3d, nn.ConvTranspose3d)):
                    module.weight.mul_(gain)
    return model


def _run(model: CascadeMVSNet, plan: ExecutionPlan) -> MVSOutput:
    batch = plane_batch(views=3, height=64, width=96)
    with torch.inference_mode():
        return model(batch.images, batch.intrinsics, batch.extrinsics, batch.depth_min, batch.depth_max, plan=plan)


def _assert_depth_close(out: MVSOutput, reference: MVSOutput, planes: float) -> None:
    """Mean |Δ depth_expectation| under ``planes`` plane spacings at every stage."""
    for a, b in zip(out.stages, reference.stages):
        assert float((a.depth_expectation - b.depth_expectation).abs().mean()) < planes * float(b.interval), a.stage


PRESETS = ["ramvsnet", "casmvsnet"]  # adaptive and variance aggregation


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("chunk_elements", [1, 1 << 20])
def test_fp32_fast_path_with_the_torch_sampler_equals_the_reference(preset: str, chunk_elements: int) -> None:
    model = _model(preset)
    reference = _run(model, ExecutionPlan.reference())
    fast = _run(model, ExecutionPlan.fast(precision="fp32", sampler="torch", chunk_elements=chunk_elements))
    for a, b in zip(fast.stages, reference.stages):
        torch.testing.assert_close(a.prob_volume, b.prob_volume, atol=5e-5, rtol=1e-4)
        torch.testing.assert_close(a.depth, b.depth, atol=1e-3 * float(b.interval), rtol=0)
        if b.distance_volume is not None:
            torch.testing.assert_close(a.distance_volume, b.distance_volume, atol=5e-5, rtol=1e-4)


@pytest.mark.parametrize("preset", PRESETS)
def test_fp32_fast_path_with_remap_stays_close_to_the_reference(preset: str) -> None:
    model = _model(preset)
    reference = _run(model, ExecutionPlan.reference())
    fast = _run(model, ExecutionPlan.fast(precision="fp32", sampler="opencv"))
    _assert_depth_close(fast, reference, 0.05)


@pytest.mark.parametrize("preset", PRESETS)
def test_bf16_fast_path_stays_close_to_the_reference(preset: str) -> None:
    """bf16 autocast runs (emulated) on any CPU; where it is native, this is what ``"auto"`` picks."""
    model = _model(preset)
    reference = _run(model, ExecutionPlan.reference())
    fast = _run(model, ExecutionPlan.fast(precision="bf16"))
    assert fast.final.prob_volume.dtype == torch.float32
    for a, b in zip(fast.stages, reference.stages):
        torch.testing.assert_close(a.prob_volume, b.prob_volume, atol=0.1, rtol=0)
    _assert_depth_close(fast, reference, 0.05)


def test_default_inference_is_the_fast_path_and_matches_an_explicit_fast_plan() -> None:
    model = _model("ramvsnet")
    batch = plane_batch(views=3, height=64, width=96)
    with torch.inference_mode():
        default = model.forward_batch(batch)
    explicit = _run(model, ExecutionPlan.fast(precision=model.inference_precision))
    for a, b in zip(default.stages, explicit.stages):
        torch.testing.assert_close(a.prob_volume, b.prob_volume, atol=0, rtol=0)


def test_plan_choice_follows_autograd_mode_and_the_model_attributes() -> None:
    model = _model("casmvsnet")
    with torch.enable_grad():
        assert model.execution_plan("cpu") == ExecutionPlan.reference("cpu")
    with torch.inference_mode():
        plan = model.execution_plan("cpu")
        assert plan.name == "fast" and plan.channels_last and plan.chunk_elements is not None
        assert plan.bf16 == bf16_supported("cpu") and plan.sampler == "auto"
        model.inference_precision = "fp32"
        assert not model.execution_plan("cpu").bf16 and not model._use_bf16(torch.device("cpu"))
        model.inference_precision = "bf16"
        assert model.execution_plan("cpu").bf16
        model.train()  # training mode without autograd: the fast layouts, float32 convolutions
        assert not model.execution_plan("cpu").bf16
        model.eval()
        model.warp_sampler = "opencv"
        assert model.execution_plan("cpu").sampler == "opencv"
        model.warp_sampler = "auto"
        model.config = replace(model.config, warp_convention="cascade-stereo")
        assert model.execution_plan("cpu").sampler == "torch"  # imported weights: exact sampling unless asked
        model.warp_sampler = "opencv"
        assert model.execution_plan("cpu").sampler == "opencv"
    assert not bf16_supported("meta")
    with torch.enable_grad():  # autograd on: the reference path whatever the mode and attributes
        assert choose_plan("cpu", training=False, precision="bf16", sampler="opencv", convention="aligned").name == (
            "reference")


def test_reference_autocast_leaves_an_outer_autocast_in_charge() -> None:
    with torch.autocast("cpu", dtype=torch.bfloat16), ExecutionPlan.reference().autocast():
        assert torch.is_autocast_enabled("cpu")
    with ExecutionPlan.fast(precision="bf16").autocast():
        assert torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16
    with ExecutionPlan.fast(precision="fp32").autocast():
        assert not torch.is_autocast_enabled("cpu")


def test_layouts_and_dtypes_of_each_path() -> None:
    image = torch.rand(1, 3, 32, 48)
    features = torch.rand(1, 8, 32, 48)
    reference, fast = ExecutionPlan.reference(), ExecutionPlan.fast(precision="bf16")
    assert reference.prepare_image(image) is image
    assert fast.prepare_image(image).is_contiguous(memory_format=torch.channels_last)
    assert reference.prepare_features(features.to(torch.bfloat16)).dtype == torch.float32
    assert fast.prepare_features(features).is_contiguous(memory_format=torch.channels_last)
    cost = torch.rand(1, 8, 4, 32, 48)
    assert reference.prepare_for_unet(cost) is cost
    prepared = fast.prepare_for_unet(cost)
    assert prepared.dtype == torch.bfloat16 and prepared.is_contiguous(memory_format=torch.channels_last_3d)


@pytest.mark.parametrize(("kind", "normalization"), [("variance", "views"), ("adaptive", "views"),
                                                      ("adaptive", "weights"), ("adaptive", "weights_floor")])
def test_build_cost_chunks_equal_the_whole_stage(kind: str, normalization: str) -> None:
    """The plan's cost builder alone, on random warps: chunked (3 planes per chunk, a ragged last chunk) float32
    equals one whole-stage aggregation; the fast layout is channels-last-3d."""
    from ramvsnet.geometry.warping import WarpResult

    torch.manual_seed(0)
    b, c, d, h, w = 1, 4, 7, 5, 6
    ref = torch.rand(b, c, h, w)
    sources = [torch.rand(b, c, d, h, w) for _ in range(2)]
    valid = [torch.rand(b, d, h, w) > 0.2 for _ in range(2)]
    hypotheses = torch.linspace(1.0, 2.0, d).view(1, d, 1, 1).expand(b, d, h, w)

    def warp_sources(planes: torch.Tensor, sampler: str):
        lo = int(round(float((planes[0, 0, 0, 0] - 1.0) * (d - 1))))
        for f, v in zip(sources, valid):
            feats = f[:, :, lo:lo + planes.shape[1]] * v[:, None, lo:lo + planes.shape[1]]
            yield WarpResult(features=feats.clone(), valid=v[:, lo:lo + planes.shape[1]].clone())

    aggregate = build_aggregation(kind, c, normalization).eval()
    with torch.inference_mode():
        whole = ExecutionPlan.reference().build_cost(aggregate, ref, warp_sources, hypotheses)
        chunked = ExecutionPlan.fast(precision="fp32", sampler="torch", chunk_elements=3 * b * c * h * w).build_cost(
            aggregate, ref, warp_sources, hypotheses)
    assert chunked.is_contiguous(memory_format=torch.channels_last_3d) and chunked.dtype == torch.float32
    torch.testing.assert_close(chunked, whole, atol=1e-6, rtol=1e-6)
