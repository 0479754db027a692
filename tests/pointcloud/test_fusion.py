"""Fusion of exact sphere depth maps, outlier rejection, round-trip geometry and θ re-fusion."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.models.fusion import theta_fusion
from ramvsnet.pointcloud.consistency import pad_source_depths, reproject_through_sources
from ramvsnet.pointcloud.fusion import FusionConfig, fuse_views
from ramvsnet.pointcloud.refusion import refuse_depth
from ramvsnet.pointcloud.run_views import load_run_views
from tests.pointcloud.sphere_rig import SPHERE_RADIUS, make_rig, write_run


@pytest.fixture(scope="module")
def rig():
    return make_rig(5, 40, 48)


def test_round_trip_of_exact_depth_is_tiny(rig) -> None:
    t = torch.from_numpy
    d = t(rig.depths).double()
    r = reproject_through_sources(d[0], t(rig.intrinsics[0]), t(rig.extrinsics[0]), pad_source_depths(d[1:2]),
                                  t(rig.intrinsics[1:2]), t(rig.extrinsics[1:2]))
    interior = r.valid[0]
    assert interior.float().mean() > 0.5
    assert np.median(r.error_px[0][interior].numpy()) < 0.05
    assert np.median(r.rel_depth[0][interior].numpy()) < 1e-3


def test_exact_depths_fuse_onto_the_sphere(tmp_path, rig) -> None:
    views = load_run_views(RunFolder.open(write_run(tmp_path / "run", rig)))
    cloud = fuse_views(views, FusionConfig(min_views=2, num_sources=4))
    radius = np.linalg.norm(cloud.points, axis=1)
    assert len(cloud.points) == cloud.masks.sum() > 0.5 * (rig.depths > 0).sum()
    assert np.median(np.abs(radius - SPHERE_RADIUS)) < 0.2 and np.abs(radius - SPHERE_RADIUS).max() < 1.0
    assert cloud.colors.shape == (len(cloud.points), 3) and cloud.colors.dtype == np.uint8


def test_corrupted_view_is_removed(tmp_path, rig) -> None:
    depths = rig.depths.copy()
    rng = np.random.default_rng(0)
    factor = rng.uniform(0.7, 1.3, depths[2].shape)
    depths[2] = np.where(depths[2] > 0, depths[2] * factor, 0).astype(np.float32)
    views = load_run_views(RunFolder.open(write_run(tmp_path / "run", rig, depths=depths)))
    cloud = fuse_views(views, FusionConfig(min_views=2, num_sources=4))
    radius = np.linalg.norm(cloud.points, axis=1)
    assert not cloud.masks[2][np.abs(factor - 1) > 0.05].any()  # gross outliers are all gone
    assert cloud.masks[2].sum() < 0.05 * (depths[2] > 0).sum()
    good = cloud.view_index != 2
    assert np.abs(radius[good] - SPHERE_RADIUS).max() < 1.0 and good.sum() > 1000


def test_photometric_mask_drops_pixels(tmp_path, rig) -> None:
    conf = np.ones_like(rig.depths)
    conf[:, :, : rig.size[1] // 2] = 0.1
    views = load_run_views(RunFolder.open(write_run(tmp_path / "run", rig, confidences=conf)))
    cloud = fuse_views(views, FusionConfig(min_views=2, min_confidence=0.5))
    assert not cloud.masks[:, :, : rig.size[1] // 2].any() and cloud.masks.any()


def test_refuse_depth_matches_theta_fusion() -> None:
    gen = torch.Generator().manual_seed(0)
    prob = torch.softmax(torch.randn(8, 6, 7, generator=gen), 0)
    sdf = torch.tanh(torch.randn(8, 6, 7, generator=gen))
    hypo = 500 + torch.arange(8.0).view(8, 1, 1) * 2 + torch.rand(1, 6, 7, generator=gen)
    for theta in (0.05, 0.1, 0.5, 1.0):
        expected = theta_fusion(prob[None], sdf[None], hypo[None], theta)[0]
        torch.testing.assert_close(refuse_depth(prob, sdf, hypo, theta), expected, rtol=1e-6, atol=1e-4)


def test_refuse_depth_follows_the_fallback_and_epsilon_of_theta_fusion() -> None:
    """The fast re-fusion and the network's θ-fusion agree for every fallback rule and guard, kept mass included."""
    from ramvsnet.models.fusion import fuse_planes
    from ramvsnet.pointcloud.refusion import refuse_depth_and_mass

    gen = torch.Generator().manual_seed(1)
    prob = torch.softmax(2 * torch.randn(8, 6, 7, generator=gen), 0)
    sdf = torch.tanh(torch.randn(8, 6, 7, generator=gen))
    hypo = 500 + torch.arange(8.0).view(8, 1, 1) * 2 + torch.rand(1, 6, 7, generator=gen)
    for fallback in ("all", "drop"):
        for eps in (0.0, 0.3):
            for theta in (0.05, 0.3):
                expected = theta_fusion(prob[None], sdf[None], hypo[None], theta, fallback, eps)[0]
                depth, mass = refuse_depth_and_mass(prob, sdf, hypo, theta, fallback, eps)
                torch.testing.assert_close(depth, expected, rtol=1e-6, atol=1e-4)
                torch.testing.assert_close(mass, fuse_planes(prob[None], sdf[None], theta).kept_mass[0])
                if fallback == "drop":
                    assert bool((depth[mass <= eps] == 0).all())


@pytest.mark.parametrize("fallback,eps", [("all", 0.0), ("all", 0.3), ("drop", 0.0), ("drop", 0.3)])
def test_refusion_is_the_network_rule_bit_for_bit_across_tiles(monkeypatch: pytest.MonkeyPatch, fallback: str,
                                                              eps: float) -> None:
    """Re-fusion tiles the pixels but calls the one rule: depth and kept mass equal theta_fusion/fuse_planes
    exactly, also with an odd width, tile boundaries inside rows and a short last tile."""
    from ramvsnet.models.fusion import fuse_planes
    from ramvsnet.pointcloud import refusion

    monkeypatch.setattr(refusion, "TILE_ELEMENTS", 8 * 64)  # 13 × 11 = 143 pixels: tiles of 64, 64 and 15
    gen = torch.Generator().manual_seed(2)
    prob = torch.softmax(2 * torch.randn(8, 13, 11, generator=gen), 0)
    sdf = torch.tanh(torch.randn(8, 13, 11, generator=gen))
    hypo = 500 + torch.arange(8.0).view(8, 1, 1) * 2 + torch.rand(1, 13, 11, generator=gen)
    for theta in (0.05, 0.3, 1.0):
        depth, mass = refusion.refuse_depth_and_mass(prob, sdf, hypo, theta, fallback, eps)
        assert torch.equal(depth, theta_fusion(prob[None], sdf[None], hypo[None], theta, fallback, eps)[0])
        assert torch.equal(mass, fuse_planes(prob[None], sdf[None], theta, fallback, eps).kept_mass[0])
