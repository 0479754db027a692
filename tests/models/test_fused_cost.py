"""The fused native cost kernels (``ramvsnet.models.fused_cost``) against the reference warp and aggregations.

The rig is chosen to reach every branch of the kernel: sources that see part of the reference frustum only
(outside the image on one side), a source camera standing inside the depth range (hypotheses behind it), plane
depths that vary per pixel (as in the refined stages), batch 2 and views of different content per batch item.
"""

from __future__ import annotations

import math
import shutil

import pytest
import torch

from ramvsnet.models import fused_cost
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.cost_volume import AdaptiveAggregation, VarianceAggregation
from ramvsnet.models.execution import ExecutionPlan
from ramvsnet.models.fused_cost import SourceViews
from tests.models.helpers import plane_batch
from tests.spy import count_calls

needs_kernels = pytest.mark.skipif(not fused_cost.available(), reason="the fused kernels were not built")


def test_the_install_built_the_kernels_where_a_c_compiler_exists() -> None:
    """The extension is optional in setup.py, so a failed build would only show as skipped tests: not here."""
    if shutil.which("cc") or shutil.which("gcc"):
        assert fused_cost.available(), "a C compiler exists but ramvsnet.models._fused_cost was not built"


def _extrinsic(yaw_deg: float, centre: tuple[float, float, float]) -> torch.Tensor:
    a = math.radians(yaw_deg)
    rot = torch.tensor([[math.cos(a), 0.0, -math.sin(a)], [0.0, 1.0, 0.0], [math.sin(a), 0.0, math.cos(a)]])
    e = torch.eye(4)
    e[:3, :3] = rot
    e[:3, 3] = -rot @ torch.tensor(centre)
    return e


def _stage(channels: int = 8, height: int = 24, width: int = 40, planes: int = 10, batch: int = 2,
           seed: int = 0) -> tuple[SourceViews, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    k = torch.tensor([[40.0, 0.0, (width - 1) / 2], [0.0, 40.0, (height - 1) / 2], [0.0, 0.0, 1.0]])
    ext = torch.stack([
        _extrinsic(0.0, (0.0, 0.0, 0.0)),
        _extrinsic(4.0, (30.0, 2.0, 0.0)),       # a small baseline
        _extrinsic(-25.0, (-120.0, 0.0, 10.0)),  # sees part of the frustum only
        _extrinsic(80.0, (-20.0, 0.0, 500.0)),   # stands inside the depth range, looking across it
    ])
    views = ext.shape[0]
    feats = [torch.randn(batch, channels, height, width, generator=gen).contiguous(memory_format=torch.channels_last)
             for _ in range(views)]
    base = torch.linspace(300.0, 800.0, planes).view(1, planes, 1, 1)
    wobble = 20.0 * torch.rand(batch, 1, height, width, generator=gen)  # per-pixel planes, as refined stages
    hypotheses = (base + wobble).contiguous()
    sources = SourceViews(feats, k.expand(batch, views, 3, 3).clone(), ext.expand(batch, views, 4, 4).clone())
    return sources, hypotheses


def _adaptive(channels: int) -> AdaptiveAggregation:
    torch.manual_seed(1)
    agg = AdaptiveAggregation(channels)
    with torch.no_grad():  # weights far from zero, so the weight net matters
        agg.project.weight.mul_(3.0)
        agg.weight_conv.weight.mul_(3.0)
    return agg


@needs_kernels
@pytest.mark.parametrize("kind", ["variance", "adaptive"])
def test_fused_cost_equals_the_reference_warp_and_aggregation(kind: str) -> None:
    sources, hypotheses = _stage()
    agg = VarianceAggregation() if kind == "variance" else _adaptive(8)
    with torch.inference_mode():
        reference = agg(sources.features[0], sources(hypotheses, "torch"))
        fused = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
        valid = [w.valid for w in sources(hypotheses, "torch")]
    # the rig reaches every branch: sources valid nowhere, somewhere and everywhere along a ray
    any_valid = torch.stack(valid).any(0)
    assert bool(any_valid.any()) and not bool(any_valid.all())
    assert 0.05 < float(valid[1].float().mean()) <= 1.0 and float(valid[2].float().mean()) < 0.9
    assert fused.shape == reference.shape and fused.dtype == torch.float32
    assert fused.is_contiguous(memory_format=torch.channels_last_3d)
    torch.testing.assert_close(fused, reference, atol=1e-4, rtol=1e-4)


def _adaptive_normalised(channels: int, normalization: str, hidden: int = 4) -> AdaptiveAggregation:
    """An adaptive aggregation whose weights span (0, 1) widely, with the weight conv's bias pulled down so that
    some voxels' weights sum below ½ of their valid views (where "weights_floor" takes the floor)."""
    torch.manual_seed(3)
    agg = AdaptiveAggregation(channels, hidden, normalization=normalization)
    with torch.no_grad():
        agg.project.weight.mul_(3.0)
        agg.weight_conv.weight.mul_(3.0)
        agg.weight_conv.bias.fill_(-1.0)
    return agg


@needs_kernels
@pytest.mark.parametrize("normalization", ["views", "weights", "weights_floor"])
@pytest.mark.parametrize(("channels", "width"), [(8, 40), (32, 37), (6, 21)])  # vector rows, and the generic loop
def test_each_normalisation_of_the_adaptive_cost_equals_the_reference(normalization: str, channels: int,
                                                                       width: int) -> None:
    sources, hypotheses = _stage(channels=channels, width=width, batch=1, planes=6)
    agg = _adaptive_normalised(channels, normalization)
    with torch.inference_mode():
        assert fused_cost.supports(agg, sources, sources.features[0])
        reference = agg(sources.features[0], sources(hypotheses, "torch"))
        fused = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
        if normalization == "weights_floor":  # the floor is reached at some voxels, the weights' sum at others
            sums = sum(agg.view_weights(w.features.sub_(sources.features[0].unsqueeze(2)).square_(),
                                        w.valid.unsqueeze(1).float()) * w.valid.unsqueeze(1)
                       for w in sources(hypotheses, "torch"))
            counts = sum(w.valid.unsqueeze(1).float() for w in sources(hypotheses, "torch"))
            seen = counts > 0
            floored = (sums < 0.5 * counts) & seen
            assert 0.02 < float(floored.sum() / seen.sum()) < 0.98
    torch.testing.assert_close(fused, reference, atol=1e-4, rtol=1e-4)


@needs_kernels
def test_the_three_normalisations_give_three_different_costs() -> None:
    """The kernel reads the normalisation: the same weights under another rule give another cost."""
    sources, hypotheses = _stage(batch=1, planes=4)
    with torch.inference_mode():
        costs = [fused_cost.fused_cost(_adaptive_normalised(8, n), sources.features[0], sources, hypotheses)
                 for n in ("views", "weights", "weights_floor")]
    for i in range(3):
        for j in range(i + 1, 3):
            assert not torch.allclose(costs[i], costs[j], atol=1e-3, rtol=1e-3)


@needs_kernels
@pytest.mark.parametrize(("channels", "hidden", "width"), [
    (32, 4, 37),  # the 8-channel dot products over 4 blocks; a row that is no multiple of 8 (the conv's tail)
    (16, 4, 8),   # one vector block per row and no tail
    (6, 4, 21),   # channels no multiple of 8: the generic projection
    (8, 3, 40),   # another hidden width: the generic projection
])
def test_every_adaptive_kernel_path_equals_the_reference(channels: int, hidden: int, width: int) -> None:
    sources, hypotheses = _stage(channels=channels, width=width, batch=1, planes=6)
    torch.manual_seed(2)
    agg = AdaptiveAggregation(channels, hidden)
    with torch.no_grad():
        agg.project.weight.mul_(3.0)
        agg.weight_conv.weight.mul_(3.0)
    with torch.inference_mode():
        reference = agg(sources.features[0], sources(hypotheses, "torch"))
        fused = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
    torch.testing.assert_close(fused, reference, atol=1e-4, rtol=1e-4)


@needs_kernels
@pytest.mark.parametrize("logit_shift", [-120.0, -30.0, -4.0, 0.0, 4.0, 30.0, 120.0])
def test_the_kernels_sigmoid_holds_over_the_whole_logit_range(logit_shift: float) -> None:
    """The kernel's vector exp is clamped to [-80, 80]: saturated weights (±120, where expf over- or underflows)
    and moderate ones give the reference's costs to float round-off."""
    sources, hypotheses = _stage(channels=16, width=37, batch=1, planes=6)
    agg = _adaptive(16)
    with torch.no_grad():
        agg.weight_conv.bias.add_(logit_shift)
    with torch.inference_mode():
        reference = agg(sources.features[0], sources(hypotheses, "torch"))
        fused = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
    scale = float(reference.abs().max())
    if scale == 0.0:  # sigmoid(-120) is 0 in float32; the clamped kernel gives at most 2e-35 of the squares
        assert float(fused.abs().max()) < 1e-30
        return
    torch.testing.assert_close(fused, reference, atol=1e-5 * scale, rtol=1e-5)


@needs_kernels
@pytest.mark.parametrize("kind", ["variance", "adaptive"])
def test_a_row_tile_with_its_row_offset_is_those_rows_of_the_whole_cost(kind: str) -> None:
    """``SourceViews.row_offset``: the kernel projects a tile's rows as the whole view's, bit for bit; the torch
    warps of the same tile (the reference camera moved by the offset) agree to round-off."""
    sources, hypotheses = _stage()
    agg = VarianceAggregation() if kind == "variance" else _adaptive(8)
    rows = slice(5, 17)
    tile = SourceViews([sources.features[0][:, :, rows], *sources.features[1:]], sources.intrinsics,
                       sources.extrinsics, row_offset=rows.start)
    with torch.inference_mode():
        whole = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
        part = fused_cost.fused_cost(agg, tile.features[0], tile, hypotheses[:, :, rows])
        torch_part = agg(tile.features[0], tile(hypotheses[:, :, rows], "torch"))
    interior = slice(1, -1)  # the adaptive weight conv's padding at the cut rows differs from the whole view's
    assert torch.equal(part[:, :, :, interior], whole[:, :, :, rows][:, :, :, interior])
    if kind == "variance":
        assert torch.equal(part, whole[:, :, :, rows])
    torch.testing.assert_close(torch_part[:, :, :, interior], whole[:, :, :, rows][:, :, :, interior],
                               atol=1e-4, rtol=1e-4)


@needs_kernels
def test_bf16_output_is_the_float32_output_rounded_to_nearest_even() -> None:
    sources, hypotheses = _stage()
    agg = _adaptive(8)
    with torch.inference_mode():
        full = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
        half = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses, dtype=torch.bfloat16)
    assert half.dtype == torch.bfloat16
    assert torch.equal(half, full.to(torch.bfloat16))


@needs_kernels
def test_an_outer_bf16_autocast_does_not_round_the_geometry() -> None:
    """The forward runs under bf16 autocast on CPUs with native bf16; the projection matrices must stay float32."""
    sources, hypotheses = _stage(batch=1)
    agg = VarianceAggregation()
    with torch.inference_mode():
        plain = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            under = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses)
    assert torch.equal(plain, under)


@needs_kernels
@pytest.mark.parametrize("kind", ["variance", "adaptive"])
def test_the_answer_does_not_depend_on_the_thread_split(kind: str) -> None:
    sources, hypotheses = _stage(planes=7, batch=1)
    agg = VarianceAggregation() if kind == "variance" else _adaptive(8)
    with torch.inference_mode():
        one = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses, threads=1)
        many = fused_cost.fused_cost(agg, sources.features[0], sources, hypotheses, threads=3)
    assert torch.equal(one, many)


@needs_kernels
def test_supports_only_what_the_kernel_computes() -> None:
    sources, hypotheses = _stage(batch=1)
    ref = sources.features[0]
    with torch.inference_mode():
        assert fused_cost.supports(VarianceAggregation(), sources, ref)
        assert not fused_cost.supports(VarianceAggregation(), lambda h, s: iter(()), ref)  # no views to read
        stereo = SourceViews(sources.features, sources.intrinsics, sources.extrinsics, convention="cascade-stereo")
        assert not fused_cost.supports(VarianceAggregation(), stereo, ref)
        assert not fused_cost.supports(torch.nn.Identity(), sources, ref)
        doubles = SourceViews([f.double() for f in sources.features], sources.intrinsics, sources.extrinsics)
        assert not fused_cost.supports(VarianceAggregation(), doubles, ref.double())
    with torch.enable_grad():
        grad_ref = ref.clone().requires_grad_(True)
        assert not fused_cost.supports(VarianceAggregation(), sources, grad_ref)


@needs_kernels
def test_the_default_inference_plan_is_fused_and_explicit_samplers_are_not() -> None:
    assert ExecutionPlan.fast("cpu").fused
    assert not ExecutionPlan.fast("cpu", sampler="torch").fused
    assert not ExecutionPlan.fast("cpu", sampler="opencv").fused
    assert not ExecutionPlan.fast("cpu", convention="cascade-stereo").fused
    assert not ExecutionPlan.reference("cpu").fused


@needs_kernels
@pytest.mark.parametrize(("preset", "normalization"), [("ramvsnet", "views"), ("ramvsnet", "weights"),
                                                       ("casmvsnet", "views")])
def test_a_fused_forward_equals_the_reference_forward(preset: str, normalization: str,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    torch.manual_seed(0)
    config = getattr(ModelConfig, preset)(num_hypotheses=(8, 4, 4), adaptive_normalization=normalization)
    model = CascadeMVSNet(config).eval()
    calls = count_calls(monkeypatch, fused_cost, "fused_cost")
    batch = plane_batch(views=3, height=64, width=96)
    with torch.inference_mode():
        args = (batch.images, batch.intrinsics, batch.extrinsics, batch.depth_min, batch.depth_max)
        reference = model(*args, plan=ExecutionPlan.reference())
        fused = model(*args, plan=ExecutionPlan.fast(precision="fp32"))
    assert len(calls) == 3  # every stage's cost came from the kernel
    for a, b in zip(fused.stages, reference.stages):
        torch.testing.assert_close(a.prob_volume, b.prob_volume, atol=1e-4, rtol=1e-4)
        torch.testing.assert_close(a.depth, b.depth, atol=1e-3 * float(b.interval), rtol=0)
