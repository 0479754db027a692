"""FPN, RFP, U-Net and heads: output shapes, odd sizes, value ranges."""

from __future__ import annotations

import pytest
import torch

from ramvsnet.models.fpn import FeaturePyramid
from ramvsnet.models.heads import DistanceHead, ProbabilityHead
from ramvsnet.models.regularization import CostRegularization
from ramvsnet.models.rfp import RecursiveFeaturePyramid


@pytest.mark.parametrize("cls", [FeaturePyramid, RecursiveFeaturePyramid])
def test_pyramids_give_three_scales(cls):
    net = cls((32, 16, 8))
    q, h, f = net(torch.randn(2, 3, 32, 64))
    assert q.shape == (2, 32, 8, 16) and h.shape == (2, 16, 16, 32) and f.shape == (2, 8, 32, 64)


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


@pytest.mark.parametrize("chunk", [1, 2, 3, 7, 9])
def test_a_cost_in_plane_chunks_gives_the_whole_cost_result(chunk: int) -> None:
    """conv0 over chunks (neighbour planes carried, zeros at the ends) equals conv0 over the whole cost; the
    builder is asked for every plane exactly once, in order."""
    from ramvsnet.models.regularization import PlaneChunks

    torch.manual_seed(0)
    unet = CostRegularization(4).eval()
    with torch.no_grad():  # BN statistics away from the identity, so folding matters
        for module in unet.modules():
            if isinstance(module, torch.nn.BatchNorm3d):
                module.running_mean.uniform_(-0.2, 0.2)
                module.running_var.uniform_(0.5, 1.5)
    cost = torch.randn(2, 4, 7, 8, 12).contiguous(memory_format=torch.channels_last_3d)
    asked: list[tuple[int, int]] = []

    def build(start: int, stop: int) -> torch.Tensor:
        asked.append((start, stop))
        return cost[:, :, start:stop].contiguous(memory_format=torch.channels_last_3d)

    with torch.no_grad():
        expected = unet(cost)
        got = unet.consume([PlaneChunks(build, 7, chunk)])
    torch.testing.assert_close(got, expected, atol=2e-5, rtol=1e-5)
    covered = [d for start, stop in asked for d in range(start, stop)]
    assert covered == list(range(7))


def test_plane_chunks_are_refused_outside_inference() -> None:
    from ramvsnet.models.regularization import PlaneChunks

    unet = CostRegularization(4).eval()
    chunks = PlaneChunks(lambda a, b: torch.zeros(1, 4, b - a, 8, 8), 4, 2)
    assert not unet.takes_plane_chunks()  # autograd is on
    with pytest.raises(RuntimeError, match="inference"):
        unet.consume([chunks])


@pytest.mark.parametrize("size", [(32, 64), (160, 96), (136, 40)])
def test_the_full_resolution_features_in_bands_equal_the_whole_map(size) -> None:
    """At inference the FPN's finest output is computed in bands of rows; it must equal the one-shot path
    (band edges inside the image, the image's own edges, a last band shorter than the others)."""
    torch.manual_seed(0)
    net = FeaturePyramid((32, 16, 8)).eval()
    net.top_down.FULL_BAND_ROWS = 24
    image = torch.randn(2, 3, *size)
    with torch.no_grad():
        banded = net(image)
        whole = net.top_down(*net.encoder(image))[0]
    for a, b in zip(banded, whole):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("chunk_bytes", [1, 3000, 10**9])
@pytest.mark.parametrize("planes", [7, 8])
def test_the_last_upsampling_in_chunks_equals_the_whole_one(chunk_bytes: int, planes: int) -> None:
    from ramvsnet.models import regularization

    torch.manual_seed(0)
    unet = CostRegularization(4).eval()
    cost = torch.randn(1, 4, planes, 10, 14).contiguous(memory_format=torch.channels_last_3d)
    with torch.no_grad():
        expected = unet(cost)
        old = regularization.UPSAMPLE_CHUNK_BYTES
        regularization.UPSAMPLE_CHUNK_BYTES = chunk_bytes
        try:
            got = unet(cost)
        finally:
            regularization.UPSAMPLE_CHUNK_BYTES = old
    torch.testing.assert_close(got, expected, atol=2e-5, rtol=1e-5)
