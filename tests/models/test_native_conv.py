"""oneDNN's fused conv + ReLU at float32 CPU inference (``ramvsnet.models.native_conv``) against torch's own ops,
on the shapes where torch's dispatcher would take its slow path (N·C·D·H ≤ 20480), and the fallbacks."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch.profiler import ProfilerActivity, profile

from ramvsnet.models import native_conv
from ramvsnet.models.heads import DistanceHead, ProbabilityHead, probability_and_distance
from tests.spy import count_calls

CL = torch.channels_last_3d


def _inputs(shape: tuple[int, ...], out_channels: int, transposed: bool, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(*shape, generator=gen).contiguous(memory_format=CL)
    c = shape[1]
    w_shape = (c, out_channels, 3, 3, 3) if transposed else (out_channels, c, 3, 3, 3)
    return x, torch.randn(*w_shape, generator=gen) * 0.1, torch.randn(out_channels, generator=gen)


@pytest.mark.skipif(not native_conv.onednn_available(), reason="torch built without oneDNN")
@pytest.mark.parametrize("stride", [1, 2])
def test_conv3d_relu_equals_torch_and_keeps_the_layout(stride: int) -> None:
    x, w, b = _inputs((1, 16, 4, 20, 24), 8, transposed=False)
    with torch.inference_mode():
        got = native_conv.conv3d_relu(x, w, b, stride, 1)
        want = F.relu(F.conv3d(x, w, b, stride, 1))
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)
    assert got.is_contiguous(memory_format=CL)


@pytest.mark.skipif(not native_conv.onednn_available(), reason="torch built without oneDNN")
def test_conv_transpose3d_relu_equals_torch() -> None:
    x, w, b = _inputs((1, 16, 3, 10, 12), 8, transposed=True)
    with torch.inference_mode():
        got = native_conv.conv_transpose3d_relu(x, w, b, 2, 1, 1)
        want = F.relu(F.conv_transpose3d(x, w, b, 2, 1, 1))
    assert got.shape == want.shape == (1, 8, 6, 20, 24)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=1e-5)


def test_autograd_bf16_and_autocast_take_torch_ops(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("the oneDNN kernel must not be called here")

    monkeypatch.setattr(native_conv, "_CONV", refuse)
    monkeypatch.setattr(native_conv, "_DECONV", refuse)
    x, w, b = _inputs((1, 8, 2, 6, 8), 4, transposed=False)
    with torch.enable_grad():
        xg = x.clone().requires_grad_(True)
        native_conv.conv3d_relu(xg, w, b, 1, 1).sum().backward()
        assert xg.grad is not None
    with torch.inference_mode():
        out = native_conv.conv3d_relu(x.to(torch.bfloat16), w.to(torch.bfloat16), b.to(torch.bfloat16), 1, 1)
        assert out.dtype == torch.bfloat16
        with torch.autocast("cpu", dtype=torch.bfloat16):
            assert native_conv.conv3d_relu(x, w, b, 1, 1).dtype == torch.bfloat16


def test_torch_dispatch_turns_the_kernels_off_inside_its_block_only(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = count_calls(monkeypatch, native_conv, "_CONV")
    x, w, b = _inputs((1, 8, 2, 6, 8), 4, transposed=False)
    with torch.inference_mode():
        with native_conv.torch_dispatch():
            inside = native_conv.conv3d_relu(x, w, b, 1, 1)
        assert calls == []
        outside = native_conv.conv3d_relu(x, w, b, 1, 1)
    assert len(calls) == (1 if native_conv.onednn_available() else 0)
    torch.testing.assert_close(inside, outside, atol=1e-5, rtol=1e-5)


def test_both_heads_in_one_conv_equal_the_two_heads() -> None:
    torch.manual_seed(0)
    prob_head, distance_head = ProbabilityHead(8).eval(), DistanceHead(8).eval()
    trunk = torch.randn(2, 8, 5, 12, 16)
    with torch.no_grad():
        prob, distance = probability_and_distance(prob_head, distance_head, trunk)
        torch.testing.assert_close(prob, prob_head(trunk), atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(distance, distance_head(trunk), atol=1e-6, rtol=1e-5)
    with torch.enable_grad():
        prob, distance = probability_and_distance(prob_head, distance_head, trunk)
        (prob.sum() + distance.sum()).backward()
    assert prob_head.conv.weight.grad is not None and distance_head.conv.weight.grad is not None


@pytest.mark.skipif(not native_conv.onednn_available(), reason="torch built without oneDNN")
def test_the_heads_take_native_code_on_small_stages_and_hooks_still_see_their_conv() -> None:
    """A stage-3 trunk of 288 rows (a row tile, or a 288-row view) has D·H·b = 18432 ≤ 20480, where torch's own
    conv3d would run slow_conv3d: the heads' convs go through native code (the head kernel where it was built,
    else oneDNN), with the same numbers."""
    torch.manual_seed(0)
    prob_head, distance_head = ProbabilityHead(8).eval(), DistanceHead(8).eval()
    trunk = torch.randn(1, 8, 8, 288, 12).contiguous(memory_format=CL)
    with torch.inference_mode():
        want_p = torch.softmax(F.conv3d(trunk, prob_head.conv.weight, None, 1, 1).squeeze(1), dim=1)
        want_s = torch.tanh(F.conv3d(trunk, distance_head.conv.weight, distance_head.conv.bias, 1, 1).squeeze(1))
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            got_p, got_s = prob_head(trunk), distance_head(trunk)
    names = {event.key for event in prof.key_averages()}
    assert "aten::slow_conv3d_forward" not in names and "aten::conv3d" not in names
    torch.testing.assert_close(got_p, want_p, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(got_s, want_s, atol=1e-5, rtol=1e-5)
    seen: list[int] = []
    prob_head.conv.register_forward_hook(lambda *_: seen.append(1))
    with torch.inference_mode():
        torch.testing.assert_close(prob_head(trunk), want_p, atol=1e-5, rtol=1e-5)
    assert seen == [1]
