"""FPN, RFP, U-Net and heads: output shapes, odd sizes, value ranges."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from ramvsnet.models import fpn
from ramvsnet.models.fpn import FeaturePyramid, add_upsampled
from ramvsnet.models.heads import DistanceHead, ProbabilityHead
from ramvsnet.models.regularization import CostRegularization
from ramvsnet.models.rfp import RecursiveFeaturePyramid


@pytest.mark.parametrize("cls", [FeaturePyramid, RecursiveFeaturePyramid])
def test_pyramids_give_three_scales(cls):
    net = cls((32, 16, 8))
    q, h, f = net(torch.randn(2, 3, 32, 64))
    assert q.shape == (2, 32, 8, 16) and h.shape == (2, 16, 16, 32) and f.shape == (2, 8, 32, 64)


@pytest.mark.parametrize("coarse_size,fine_size", [((4, 5), (8, 10)), ((3, 4), (7, 9)), ((4, 4), (8, 9))])
def test_add_upsampled_is_interpolate_plus_add(coarse_size, fine_size):
    """The broadcast 2×2 path and the interpolate fallback give the numbers (and gradients) of the plain sum."""
    gen = torch.Generator().manual_seed(0)
    coarse = torch.randn(2, 3, *coarse_size, generator=gen, requires_grad=True)
    fine = torch.randn(2, 3, *fine_size, generator=gen, requires_grad=True)
    with torch.no_grad():
        assert torch.equal(add_upsampled(coarse, fine), F.interpolate(coarse, size=fine_size, mode="nearest") + fine)
    out = add_upsampled(coarse, fine)
    out.pow(2).sum().backward()
    got = coarse.grad.clone(), fine.grad.clone()
    coarse.grad = fine.grad = None
    (F.interpolate(coarse, size=fine_size, mode="nearest") + fine).pow(2).sum().backward()
    torch.testing.assert_close(got[0], coarse.grad)
    torch.testing.assert_close(got[1], fine.grad)


@pytest.mark.parametrize("channels_last", [False, True])
def test_add_upsampled_keeps_a_channels_last_layout(channels_last):
    gen = torch.Generator().manual_seed(1)
    layout = torch.channels_last if channels_last else torch.contiguous_format
    coarse = torch.randn(2, 5, 3, 4, generator=gen).contiguous(memory_format=layout)
    fine = torch.randn(2, 5, 6, 8, generator=gen).contiguous(memory_format=layout)
    out = add_upsampled(coarse, fine)
    assert torch.equal(out, F.interpolate(coarse, size=(6, 8), mode="nearest") + fine)
    assert out.is_contiguous(memory_format=layout)
    into = add_upsampled(coarse, fine, into_fine=True)  # the inference pyramid's variant: the sum in fine's memory
    assert torch.equal(into, out) and torch.equal(fine, out) and into.data_ptr() == fine.data_ptr()
    assert into.is_contiguous(memory_format=layout)


@pytest.mark.parametrize("channels_last", [False, True])
def test_finest_output_on_a_scratch_coarse_map_gives_the_same_numbers(channels_last):
    """``scratch=True`` adds the lateral bias into the coarse map in place instead of into a copy."""
    torch.manual_seed(4)
    lateral, out = torch.nn.Conv2d(8, 32, 1), torch.nn.Conv2d(32, 8, 3, padding=1, bias=False)
    layout = torch.channels_last if channels_last else torch.contiguous_format
    coarse = torch.randn(1, 32, 6, 7).contiguous(memory_format=layout)
    fine = torch.randn(1, 8, 12, 14).contiguous(memory_format=layout)
    with torch.no_grad():
        want = fpn.finest_output(coarse, fine, lateral, out)
        scratch = coarse.clone()
        got = fpn.finest_output(scratch, fine, lateral, out, scratch=True)
        assert torch.equal(got, want)
        assert torch.equal(scratch, coarse + lateral.bias.view(1, -1, 1, 1))  # used as the scratch it was


def _pyramid_with_random_statistics(seed: int) -> FeaturePyramid:
    torch.manual_seed(seed)
    net = FeaturePyramid().eval()
    for module in net.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.normal_()
            module.running_var.uniform_(0.5, 2.0)
            module.weight.data.normal_()
            module.bias.data.normal_()
    for param in net.top_down.parameters():
        param.data.normal_(0.0, 0.3)
    return net


@pytest.mark.parametrize("shape,channels_last", [((2, 3, 32, 48), False), ((1, 3, 64, 80), True),
                                                 ((1, 3, 36, 44), True), ((1, 3, 20, 28), False)])
def test_the_inference_pyramid_equals_the_reference_top_down(shape, channels_last, monkeypatch):
    """The finest output without its 32-channel map (phase convs) gives the direct path's numbers and layout."""
    net = _pyramid_with_random_statistics(0)
    image = torch.randn(*shape, generator=torch.Generator().manual_seed(2))
    if channels_last:
        image = image.contiguous(memory_format=torch.channels_last)
    calls = []
    original = fpn.finest_output
    monkeypatch.setattr(fpn, "finest_output", lambda *args, **kw: calls.append(1) or original(*args, **kw))
    with torch.no_grad():
        reference = net.top_down(*net.encoder(image))[0]
        fast = net(image)
    assert calls, "the inference path was not taken"
    for want, got in zip(reference, fast):
        assert got.shape == want.shape
        assert got.is_contiguous(memory_format=torch.channels_last) == want.is_contiguous(
            memory_format=torch.channels_last)
        torch.testing.assert_close(got, want, atol=1e-5 * float(want.abs().max()), rtol=1e-5)


def test_the_pyramid_trains_through_the_direct_path(monkeypatch):
    net = _pyramid_with_random_statistics(0).train()
    monkeypatch.setattr(fpn, "finest_output", lambda *args, **kw: pytest.fail("the inference path ran in training"))
    outputs = net(torch.randn(2, 3, 32, 32))
    sum(o.sum() for o in outputs).backward()
    assert net.top_down.lateral_full.weight.grad is not None
    net.eval()
    outputs = net(torch.randn(1, 3, 32, 32))  # eval with autograd on: still the direct path
    assert outputs[2].requires_grad


def test_rfp_feedback_changes_the_features():
    torch.manual_seed(0)
    rfp = RecursiveFeaturePyramid().eval()
    image = torch.randn(1, 3, 32, 32)
    with torch.no_grad():
        plain = rfp.top_down(*rfp.encoder(image))[0]
        fused = rfp(image)
    assert not torch.allclose(plain[0], fused[0])


@pytest.mark.parametrize("size", [(8, 8, 16), (4, 8, 8), (5, 7, 9), (1, 4, 4)])
def test_unet_any_volume_size(size):
    unet = CostRegularization(in_channels=6, base_channels=4).eval()  # BN needs >1 voxel in training
    x = torch.randn(1, 6, *size)
    trunk = unet(x)
    assert trunk.shape == (1, 4, *size)
    prob = ProbabilityHead(4)(trunk)
    dist = DistanceHead(4)(trunk)
    assert prob.shape == dist.shape == (1, *size)
    torch.testing.assert_close(prob.sum(1), torch.ones(1, *size[1:]))
    assert bool((dist.abs() < 1).all())


def test_consume_frees_the_cost_once_the_first_conv_has_read_it() -> None:
    """The cost volume is the largest tensor of a forward; the U-Net must not keep it alive past its first conv."""
    import weakref

    torch.manual_seed(0)
    unet = CostRegularization(4).eval()
    cost = torch.randn(1, 4, 4, 8, 8)
    with torch.no_grad():  # no autograd graph, which would hold the cost for the backward
        expected = unet(cost)
    alive_at_second_level: list[bool] = []
    ref = weakref.ref(cost)
    unet.down1.register_forward_pre_hook(lambda module, args: alive_at_second_level.append(ref() is not None))
    costs = [cost]
    del cost
    with torch.no_grad():
        got = unet.consume(costs)
    assert costs == [] and alive_at_second_level == [False]
    torch.testing.assert_close(got, expected)


def test_heads_without_autograd_equal_the_autograd_path() -> None:
    """Without autograd both heads run as one two-channel conv (and through the native kernel where it is built);
    the numbers are those of the module path with autograd, at batch 2."""
    from ramvsnet.models.heads import probability_and_distance

    torch.manual_seed(0)
    prob_head, distance_head = ProbabilityHead(8).eval(), DistanceHead(8).eval()
    trunk = torch.randn(2, 8, 5, 9, 12)
    want_p, want_s = prob_head(trunk).detach(), distance_head(trunk).detach()  # grad mode: the modules' path
    with torch.no_grad():
        alone = prob_head(trunk)
        prob, distance = probability_and_distance(prob_head, distance_head, trunk)
    for got, want in ((alone, want_p), (prob, want_p), (distance, want_s)):
        torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(prob.sum(dim=1), torch.ones(2, 9, 12), atol=1e-6, rtol=0)
