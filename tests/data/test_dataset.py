from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from ramvsnet.data.dataset import DatasetConfig, MVSDataset, collate_samples, select_sources
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from tests.scene_factory import write_plane_scene


def _reprojection_error(sample, source: int, depth_scale: float = 1.0) -> float:
    """Mean |I_ref(p) − I_src(π(p at GT depth))| over pixels whose reprojection lands inside the source."""
    images = sample.images.permute(0, 2, 3, 1).numpy()
    k_ref, k_src = sample.intrinsics[0].double().numpy(), sample.intrinsics[source].double().numpy()
    e_ref, e_src = sample.extrinsics[0].double().numpy(), sample.extrinsics[source].double().numpy()
    h, w = images.shape[1:3]
    v, u = np.mgrid[0:h, 0:w]
    rays = np.linalg.inv(k_ref) @ np.stack([u.ravel(), v.ravel(), np.ones(h * w)])
    cam = rays * sample.depth_gt.numpy().ravel() * depth_scale
    world = np.linalg.inv(e_ref) @ np.vstack([cam, np.ones(h * w)])
    pix = k_src @ (e_src @ world)[:3]
    uv = (pix[:2] / pix[2]).reshape(2, h, w).astype(np.float32)
    inside = (uv[0] >= 0) & (uv[0] <= w - 1) & (uv[1] >= 0) & (uv[1] <= h - 1)
    warped = cv2.remap(images[source], uv[0], uv[1], cv2.INTER_LINEAR)
    assert inside.mean() > 0.5
    return float(np.abs(warped - images[0])[inside].mean())


@pytest.fixture
def scene6(tmp_path: Path):
    return load_scene_folder(write_plane_scene(tmp_path / "six", num_views=6, height=48, width=72, seed=3,
                                               texture_px=14.0, regions=True))


@pytest.mark.parametrize("num_views", [2, 3, 6])
def test_shapes_for_any_view_count(scene6, num_views: int) -> None:
    dataset = MVSDataset([scene6], DatasetConfig(num_views=num_views))
    assert len(dataset) == 6
    sample = dataset[2]
    assert sample.images.shape == (num_views, 3, 64, 64)  # 48×72 → multiples of 32
    assert sample.images.dtype == torch.float32 and 0 <= sample.images.min() and sample.images.max() <= 1
    assert sample.intrinsics.shape == (num_views, 3, 3) and sample.extrinsics.shape == (num_views, 4, 4)
    assert sample.depth_gt.shape == (64, 64) and sample.mask.dtype == torch.bool and sample.mask.all()
    assert sample.textureless.shape == (64, 64) and sample.boundary.dtype == torch.bool
    assert float(sample.depth_min) == pytest.approx(480) and float(sample.depth_max) == pytest.approx(720)
    assert sample.view_ids[0] == 2 and len(set(sample.view_ids.tolist())) == num_views
    assert sample.view_ids[1:].tolist() == [s for s, _ in scene6.pairs[2]][:num_views - 1]


@pytest.mark.parametrize("config", [
    DatasetConfig(num_views=3),                                        # resize 48×72 → 64×64 (aspect change)
    DatasetConfig(num_views=3, max_size=40),                           # shrink, then snap: 32×32
    DatasetConfig(num_views=3, height=32, width=64, mode="test"),      # centre crop, non-square
    DatasetConfig(num_views=3, height=32, width=32, mode="train"),     # random crop
    DatasetConfig(num_views=3, height=64, width=96, mode="train"),     # enlarge then crop
    DatasetConfig(num_views=3, height=32, width=32, mode="train", max_zoom=2.0),  # zoom, then crop
])
def test_geometry_stays_photo_consistent(scene6, config: DatasetConfig) -> None:
    """Warping the source with GT depth and the sample's cameras reproduces the reference image."""
    dataset = MVSDataset([scene6], config)
    sample = dataset[1]
    if config.height:
        assert sample.images.shape[-2:] == (config.height, config.width)
    for source in (1, 2):
        good = _reprojection_error(sample, source)
        near = min(_reprojection_error(sample, source, depth_scale=s) for s in (0.97, 1.03))
        wrong = _reprojection_error(sample, source, depth_scale=0.8)
        assert good < 0.01 and good < near and wrong > 2.5 * good, (good, near, wrong)


def test_zoom_augmentation_scales_views_up_to_native(scene6) -> None:
    """max_zoom draws a per-item scale in [cover, native]: 48×72 views cover 32×32 at 32×48 (f × 2/3)."""
    plain = MVSDataset([scene6], DatasetConfig(num_views=3, height=32, width=32, mode="train", seed=1))
    zoomed = MVSDataset([scene6], DatasetConfig(num_views=3, height=32, width=32, mode="train", seed=1,
                                                max_zoom=4.0))
    native_focal = float(scene6.views[0].cam.intrinsic[0, 0])
    ratios = []
    for epoch in range(8):
        zoomed.set_epoch(epoch)
        plain.set_epoch(epoch)
        sample = zoomed[0]
        assert sample.images.shape[-2:] == (32, 32)
        assert np.allclose(sample.intrinsics[:, 0, 0], sample.intrinsics[0, 0, 0])  # one zoom for all views
        ratios.append(float(sample.intrinsics[0, 0, 0]) / float(plain[0].intrinsics[0, 0, 0]))
        assert float(sample.intrinsics[0, 0, 0]) <= native_focal * 1.02  # never past the native size
    assert min(ratios) >= 0.99 and max(ratios) > 1.15 and len({round(r, 3) for r in ratios}) > 2
    with pytest.raises(InputError, match="max_zoom"):
        DatasetConfig(max_zoom=0.5)


def test_too_few_sources_repeat_the_best(plane_scene: Path) -> None:
    scene = load_scene_folder(plane_scene)
    sample = MVSDataset([scene], DatasetConfig(num_views=5))[0]
    assert sample.view_ids.tolist() == [0, 1, 2, 1, 2]
    assert select_sources([4, 9], 5, None, None) == [4, 9, 4, 9, 4]
    with pytest.raises(ValueError):
        select_sources([], 2, None, None)


def test_deterministic_sampling_per_seed_and_epoch(scene6) -> None:
    config = DatasetConfig(num_views=3, height=32, width=32, mode="train", source_candidates=5, seed=7)
    a, b = MVSDataset([scene6], config), MVSDataset([scene6], config)
    for index in range(6):
        assert torch.equal(a[index].images, b[index].images) and torch.equal(a[index].view_ids, b[index].view_ids)
    draws = []
    for epoch in range(6):
        a.set_epoch(epoch)
        draws.append([tuple(a.view_ids(i)) for i in range(6)])
        sample = a[0]
        assert sample.view_ids.tolist() == list(draws[-1][0])
    assert len({tuple(d) for d in draws}) > 1  # changes with the epoch
    for draw in draws:
        for index, ids in enumerate(draw):
            ranked = [s for s, _ in scene6.pairs[index]]
            assert ids[0] == index and set(ids[1:]) <= set(ranked[:5])
            assert [ranked.index(s) for s in ids[1:]] == sorted(ranked.index(s) for s in ids[1:])
    a.set_epoch(3)
    b.set_epoch(3)
    assert torch.equal(a[2].images, b[2].images)
    other = MVSDataset([scene6], DatasetConfig(num_views=3, height=32, width=32, mode="train",
                                               source_candidates=5, seed=8))
    assert any(not torch.equal(other[i].images, a[i].images) for i in range(6))
    test_mode = MVSDataset([scene6], DatasetConfig(num_views=3, source_candidates=5))
    assert test_mode.view_ids(0) == [0, *[s for s, _ in scene6.pairs[0]][:2]]


def test_collate_and_dataloader(scene6, plane_scene: Path) -> None:
    dataset = MVSDataset([scene6], DatasetConfig(num_views=3, height=32, width=64))
    loader = torch.utils.data.DataLoader(dataset, batch_size=4, collate_fn=collate_samples)
    batch = next(iter(loader))
    assert batch.images.shape == (4, 3, 3, 32, 64) and batch.intrinsics.shape == (4, 3, 3, 3)
    assert batch.depth_min.shape == (4,) and batch.depth_gt.shape == (4, 32, 64) and batch.mask.all()
    assert batch.view_ids.shape == (4, 3) and batch.scene == ["six"] * 4 and batch.num_views == 3
    for depth in (Path(plane_scene) / "depths").iterdir():
        depth.unlink()
    nodepth = MVSDataset([load_scene_folder(plane_scene)], DatasetConfig(num_views=3, height=32, width=64))
    assert nodepth[0].depth_gt is None and nodepth[0].mask is None
    mixed = collate_samples([dataset[0], nodepth[0]])
    assert mixed.mask[0].all() and not mixed.mask[1].any() and (mixed.depth_gt[1] == 0).all()
    assert collate_samples([nodepth[0]]).depth_gt is None


def test_view_counts_drawn_per_item_are_the_full_item_cut_short(scene6) -> None:
    """``min_views``: each train item's N lies in [min_views, num_views], every N occurs, the sources and crop are
    those the N = num_views item draws (so an item with N = num_views is unchanged), and the draw is repeatable."""
    base = DatasetConfig(num_views=5, height=32, width=32, mode="train", source_candidates=5, max_zoom=2.0, seed=4)
    full = MVSDataset([scene6], base)
    mixed = MVSDataset([scene6], DatasetConfig(**{**base.__dict__, "min_views": 2}))
    counts = set()
    for epoch in range(4):
        full.set_epoch(epoch)
        mixed.set_epoch(epoch)
        for index in range(6):
            whole, cut = full[index], mixed[index]
            n = cut.images.shape[0]
            counts.add(n)
            assert 2 <= n <= 5 and cut.view_ids.tolist() == whole.view_ids.tolist()[:n]
            assert torch.equal(cut.images, whole.images[:n]) and torch.equal(cut.depth_gt, whole.depth_gt)
            assert mixed.view_ids(index) == cut.view_ids.tolist()
    assert counts == {2, 3, 4, 5}
    again = MVSDataset([scene6], DatasetConfig(**{**base.__dict__, "min_views": 2}))
    again.set_epoch(3)
    assert [again[i].view_ids.tolist() for i in range(6)] == [mixed[i].view_ids.tolist() for i in range(6)]
    test_mode = MVSDataset([scene6], DatasetConfig(num_views=5, min_views=2))
    assert all(test_mode[i].images.shape[0] == 5 for i in range(6))
    batch = collate_samples([mixed[i] for i in range(6)])  # trimmed to the smallest N
    smallest = min(mixed[i].images.shape[0] for i in range(6))
    assert batch.images.shape[:2] == (6, smallest) and batch.view_ids.shape == (6, smallest)
    assert batch.intrinsics.shape[1] == batch.extrinsics.shape[1] == smallest


def test_user_mistakes(plane_scene: Path) -> None:
    for kwargs, source in [({"num_views": 1}, "--views"), ({"height": 32}, "--width"),
                           ({"height": 48, "width": 64}, "--height"), ({"height": 64, "width": 100}, "--width"),
                           ({"max_size": 16}, "--max-size"), ({"mode": "val"}, "mode"),
                           ({"num_views": 4, "source_candidates": 2}, "source_candidates"),
                           ({"num_views": 4, "min_views": 5}, "min_views"), ({"min_views": 1}, "min_views")]:
        with pytest.raises(InputError) as info:
            DatasetConfig(**kwargs)
        assert info.value.source == source
    (plane_scene / "depths" / "00000001.pfm").unlink()
    scene = load_scene_folder(plane_scene)
    with pytest.raises(InputError) as info:
        MVSDataset([scene], DatasetConfig(mode="train"))
    assert info.value.field == "depths"
    MVSDataset([scene], DatasetConfig(mode="test"))
