"""FPN, RFP, U-Net and heads: output shapes, odd sizes, value ranges."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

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
