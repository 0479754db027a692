from pathlib import Path

import numpy as np
import pytest

from ramvsnet.data.dataset import DatasetConfig, MVSDataset
from ramvsnet.data.dtu_training import (
    DTU_TEST_SCANS,
    DTU_TRAIN_SCANS,
    DTU_VAL_SCANS,
    DTULayout,
    find_dtu_scans,
    load_dtu_training,
)
from ramvsnet.errors import InputError
from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.images import write_image
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import write_pfm

# A tiny copy of the real layout: 32×40 images, 72×96 raw depth → halved 36×48 → centre crop rows 2.., cols 4..
TINY = DTULayout(image_size=(32, 40), cam_downscale=4, raw_depth_size=(72, 96), depth_stride=2)
# "Original" camera of the raw depth; the image camera is K/2 shifted by the crop, the cam file that over 4.
K_RAW = np.array([[90.0, 0.0, 47.3], [0.0, 88.0, 36.1], [0.0, 0.0, 1.0]])
K_IMAGE = np.array([[45.0, 0.0, 47.3 / 2 - 4], [0.0, 44.0, 36.1 / 2 - 2], [0.0, 0.0, 1.0]])
VIEWS = (0, 1, 2)


def _raw_depth(view: int) -> np.ndarray:
    v, u = np.mgrid[0:72, 0:96]
    return (500.0 + u + 100 * v + 10000 * view).astype(np.float32)


def _write_tree(root: Path, scans=(5, 7), lights=(0, 3), with_masks: bool = True) -> Path:
    for view in VIEWS:
        extrinsic = np.eye(4)
        extrinsic[0, 3] = -10.0 * view
        k_file = K_IMAGE.copy()
        k_file[:2] /= 4
        write_cam_file(root / "Cameras" / "train" / f"{view:08d}_cam.txt", CamFile(extrinsic, k_file, 425.0, 2.5))
    write_pair_file(root / "Cameras" / "pair.txt",
                    {v: [(s, 1.0 / (1 + abs(s - v))) for s in VIEWS if s != v] for v in VIEWS})
    rng = np.random.default_rng(0)
    for scan in scans:
        for view in VIEWS:
            for light in lights:
                image = rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)
                write_image(root / "Rectified" / f"scan{scan}_train" / f"rect_{view + 1:03d}_{light}_r5000.png",
                            image)
            write_pfm(root / "Depths_raw" / f"scan{scan}" / f"depth_map_{view:04d}.pfm", _raw_depth(view))
            if with_masks:
                mask = np.full((72, 96), 200, np.uint8)
                mask[:, :50] = 5  # below DTU's threshold of 10: invalid
                mask[:, 50:60] = 40  # above 10: valid although dark
                write_image(root / "Depths_raw" / f"scan{scan}" / f"depth_visual_{view:04d}.png", mask)
    return root


def test_splits_are_disjoint_mvsnet_lists() -> None:
    assert (len(DTU_TRAIN_SCANS), len(DTU_VAL_SCANS), len(DTU_TEST_SCANS)) == (79, 18, 22)
    assert not set(DTU_TRAIN_SCANS) & set(DTU_VAL_SCANS) | set(DTU_TRAIN_SCANS) & set(DTU_TEST_SCANS)


def test_real_layout_crop() -> None:
    resample = DTULayout().depth_resample
    assert (resample.stride, resample.top, resample.left) == (2, 44, 80)


def test_reads_tiny_tree_as_scene_folders(tmp_path: Path) -> None:
    root = _write_tree(tmp_path / "dtu")
    assert find_dtu_scans(root) == [5, 7]
    scenes = load_dtu_training(root, lights=(0, 3), layout=TINY)
    assert [s.name for s in scenes] == ["scan5_l0", "scan5_l3", "scan7_l0", "scan7_l3"]
    scene = scenes[1]
    assert scene.image_size == (32, 40) and scene.view_ids == [0, 1, 2] and scene.has_depths
    view = scene.views[2]
    assert view.image_path.name == "rect_003_3_r5000.png"
    np.testing.assert_allclose(view.cam.intrinsic, K_IMAGE)
    assert view.cam.depth_range == (425.0, 425.0 + 2.5 * 191)
    depth = view.load_depth()
    expected = _raw_depth(2)[::2, ::2][2:34, 4:44]
    valid = np.ones((72, 96), bool)
    valid[:, :50] = False
    valid = valid[::2, ::2][2:34, 4:44]
    np.testing.assert_array_equal(depth, np.where(valid, expected, 0))


def test_depth_pixel_lines_up_with_the_image_intrinsics(tmp_path: Path) -> None:
    """A point seen at raw pixel (c, r) by the raw camera lands, through the scaled cam, on the image pixel
    whose loaded depth came from raw pixel (c, r)."""
    root = _write_tree(tmp_path / "dtu", scans=(5,), lights=(0,), with_masks=False)
    view = load_dtu_training(root, lights=(0,), layout=TINY)[0].views[0]
    depth = view.load_depth()
    for c, r in [(8, 4), (30, 20), (86, 66)]:
        point = np.linalg.inv(K_RAW) @ np.array([c, r, 1.0]) * 700.0
        pix = view.cam.intrinsic @ point
        u, v = pix[:2] / pix[2]
        assert u == pytest.approx(round(u)) and v == pytest.approx(round(v))
        assert depth[round(v), round(u)] == _raw_depth(0)[r, c]


def test_dataset_over_dtu(tmp_path: Path) -> None:
    scenes = load_dtu_training(_write_tree(tmp_path / "dtu"), lights=(0, 3), layout=TINY)
    dataset = MVSDataset(scenes, DatasetConfig(num_views=3, height=32, width=32, mode="train"))
    assert len(dataset) == 4 * 3
    sample = dataset[4]
    assert sample.scene == "scan5_l3" and sample.images.shape == (3, 3, 32, 32)
    assert sample.mask.shape == (32, 32) and sample.mask.any() and not sample.mask.all()


def test_missing_files(tmp_path: Path) -> None:
    root = _write_tree(tmp_path / "dtu", scans=(5,), lights=(0,))
    with pytest.raises(InputError) as info:
        load_dtu_training(root, lights=(0, 1), layout=TINY)
    assert info.value.source.endswith("rect_001_1_r5000.png")
    with pytest.raises(InputError) as info:
        load_dtu_training(root, scans=[9], lights=(0,), layout=TINY)
    assert info.value.source.endswith("scan9_train")
    with pytest.raises(InputError) as info:
        load_dtu_training(root, lights=(0,))  # real layout: 32×40 images are the wrong size
    assert info.value.field == "size"
    (root / "Depths_raw" / "scan5" / "depth_map_0001.pfm").unlink()
    with pytest.raises(InputError) as info:
        load_dtu_training(root, lights=(0,), layout=TINY)
    assert info.value.source.endswith("depth_map_0001.pfm")
