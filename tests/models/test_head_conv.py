"""The heads' native 3×3×3 conv (``ramvsnet.models.head_conv``) against ``F.conv3d``, where it applies and where
it must not."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from ramvsnet.models import head_conv, native_conv
from ramvsnet.models.heads import DistanceHead, ProbabilityHead, probability_and_distance
from tests.spy import count_calls

CL = torch.channels_last_3d
needs_kernel = pytest.mark.skipif(not head_conv.available(), reason="the head conv kernel was not built")


def _inputs(shape: tuple[int, ...], outputs: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(*shape, generator=gen)
    return x, torch.randn(outputs, shape[1], 3, 3, 3, generator=gen) * 0.1, torch.randn(outputs, generator=gen)


@needs_kernel
@pytest.mark.parametrize("shape", [(1, 8, 8, 20, 75), (2, 16, 3, 5, 9), (1, 8, 1, 1, 1), (1, 8, 2, 1, 2),
                                   (1, 64, 4, 3, 130), (1, 8, 5, 2, 1)])
@pytest.mark.parametrize("outputs", [1, 2])
@pytest.mark.parametrize("layout", [CL, torch.contiguous_format])
@pytest.mark.parametrize("threads", [1, 3])
def test_equals_conv3d_with_zero_padding(shape, outputs, layout, threads) -> None:
    """Sizes cover rows shorter and longer than the kernel's 64-pixel blocks (and not multiples of 8), single
    planes, rows and columns, eight channel blocks, both layouts, and plane ranges split over threads."""
    x, w, b = _inputs(shape, outputs)
    x = x.contiguous(memory_format=layout)
    with torch.inference_mode():
        assert head_conv.supports(x, w)
        got = head_conv.head_conv3d(x, w, b, threads=threads)
        want = F.conv3d(x.contiguous(), w, b, padding=1)
    assert got.shape == want.shape and got.is_contiguous() and got.dtype == torch.float32
    torch.testing.assert_close(got, want, atol=2e-5, rtol=1e-5)


@needs_kernel
def test_without_bias_and_with_a_strided_trunk() -> None:
    x, w, _ = _inputs((1, 16, 4, 6, 10), 2)
    view = x[:, 8:]  # 8 channels of a 16-channel tensor: not contiguous in any layout
    with torch.inference_mode():
        torch.testing.assert_close(head_conv.head_conv3d(view, w[:, 8:]), F.conv3d(view, w[:, 8:], None, padding=1),
                                   atol=2e-5, rtol=1e-5)


def test_supports_refuses_what_the_kernel_does_not_compute() -> None:
    x, w, _ = _inputs((1, 8, 2, 4, 4), 2)
    with torch.inference_mode():
        assert head_conv.supports(x, w) == head_conv.available()
        assert not head_conv.supports(x[:, :4], w[:, :4])  # 4 channels: not a multiple of 8
        assert not head_conv.supports(x, torch.randn(3, 8, 3, 3, 3))  # three outputs
        assert not head_conv.supports(x, torch.randn(2, 8, 1, 3, 3))  # not 3×3×3
        assert not head_conv.supports(x.to(torch.bfloat16), w.to(torch.bfloat16))
        assert not head_conv.supports(x.double(), w.double())
    with torch.enable_grad():
        assert not head_conv.supports(x.requires_grad_(True), w)


@needs_kernel
def test_native_conv3d_sends_head_shapes_to_the_kernel_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """One or two outputs at stride 1 and padding 1 take the kernel; more outputs, another stride, autograd and
    ``torch_dispatch()`` do not."""
    calls = count_calls(monkeypatch, head_conv, "head_conv3d")
    x, w, b = _inputs((1, 8, 3, 6, 8), 2)
    x = x.contiguous(memory_format=CL)
    with torch.inference_mode():
        native_conv.conv3d(x, w, b, 1, 1)
        assert len(calls) == 1
        native_conv.conv3d(x, torch.randn(4, 8, 3, 3, 3), None, 1, 1)
        native_conv.conv3d(x, w, b, 2, 1)
        with native_conv.torch_dispatch():
            native_conv.conv3d(x, w, b, 1, 1)
    with torch.enable_grad():
        native_conv.conv3d(x, w.clone().requires_grad_(True), b, 1, 1)
    assert len(calls) == 1


@needs_kernel
def test_the_heads_run_on_the_kernel_with_the_numbers_of_their_modules(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = count_calls(monkeypatch, head_conv, "head_conv3d")
    torch.manual_seed(0)
    prob_head, distance_head = ProbabilityHead(8).eval(), DistanceHead(8).eval()
    trunk = torch.randn(1, 8, 6, 17, 70).contiguous(memory_format=CL)
    with torch.inference_mode():
        prob, distance = probability_and_distance(prob_head, distance_head, trunk)
        alone = prob_head(trunk)
    assert len(calls) == 2
    with torch.no_grad(), native_conv.torch_dispatch():
        want_p, want_s = prob_head(trunk), distance_head(trunk)
    torch.testing.assert_close(prob, want_p, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(alone, want_p, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(distance, want_s, atol=1e-5, rtol=1e-5)
