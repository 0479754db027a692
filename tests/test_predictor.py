"""The library API: ramvsnet.load and Predictor.predict against the command-line inference."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import ramvsnet
from ramvsnet.cli import main
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.io.pfm import read_pfm


def _views(scene_root, ids):
    scene = load_scene_folder(scene_root)
    images = np.stack([scene.views[i].load_image() for i in ids])
    intrinsics = np.stack([scene.views[i].cam.intrinsic for i in ids])
    extrinsics = np.stack([scene.views[i].cam.extrinsic for i in ids])
    return scene, images, intrinsics, extrinsics


def test_predict_matches_infer_for_numpy_and_torch_inputs(plane_scene, tmp_path):
    out = tmp_path / "run"
    assert main(["infer", str(plane_scene), "--out", str(out), "--views", "2", "--only", "0", "--quiet",
                 "--precision", "fp32"]) == 0
    scene, images, k, e = _views(plane_scene, [0, scene_sources(plane_scene)])
    predictor = ramvsnet.load("ramvsnet")
    pred = predictor.predict(images, k, e, scene.views[0].cam.depth_range, precision="fp32")
    expected = read_pfm(out / "depth" / "00000000.pfm")
    assert pred.depth.shape == expected.shape == images.shape[1:3]
    np.testing.assert_allclose(pred.depth, expected, rtol=1e-5, atol=1e-3)
    chw = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
    again = predictor.predict(chw, torch.from_numpy(k), torch.from_numpy(e), scene.views[0].cam.depth_range,
                              precision="fp32")
    np.testing.assert_allclose(again.depth, pred.depth, rtol=1e-5, atol=1e-3)
    assert len(pred.stages) == 3 and pred.stages[-1].prob.shape[1:] == images.shape[1:3]
    assert pred.kept_mass is not None and pred.kept_mass.shape == pred.depth.shape
    tiled = predictor.predict(images, k, e, scene.views[0].cam.depth_range, precision="fp32", stage_memory_mb=0.01)
    np.testing.assert_allclose(tiled.depth, pred.depth, rtol=1e-5, atol=1e-3)
    assert predictor.model.stage_memory_mb == 0.01  # reaches the network (tiles: tests/models/test_tiling.py)
    with pytest.raises(InputError, match="stage_memory_mb"):
        predictor.predict(images, k, e, scene.views[0].cam.depth_range, stage_memory_mb=0)


def test_predict_upscale_matches_infer_upscale(plane_scene, tmp_path):
    """upscale=2 returns maps at the given images' size, as `infer --upscale 2` writes them."""
    out = tmp_path / "run"
    assert main(["infer", str(plane_scene), "--out", str(out), "--views", "2", "--only", "0", "--quiet",
                 "--precision", "fp32", "--upscale", "2"]) == 0
    scene, images, k, e = _views(plane_scene, [0, scene_sources(plane_scene)])
    predictor = ramvsnet.load("ramvsnet")
    pred = predictor.predict(images, k, e, scene.views[0].cam.depth_range, precision="fp32", upscale=2)
    expected = read_pfm(out / "depth" / "00000000.pfm")
    assert pred.depth.shape == expected.shape == images.shape[1:3]
    # infer enlarges the uint8 images, predict their float copy: the same cubic up to rounding
    assert np.median(np.abs(pred.depth - expected) / expected) < 1e-3
    assert [s.prob.shape[1:] for s in pred.stages] == [s.depth.shape for s in pred.stages]
    assert pred.stages[-1].prob.shape[1:] == images.shape[1:3]
    plain = predictor.predict(images, k, e, scene.views[0].cam.depth_range, precision="fp32")
    assert not np.allclose(plain.depth, pred.depth)
    for bad in (0, 5, 1.5, True):
        with pytest.raises(InputError, match="upscale"):
            predictor.predict(images, k, e, scene.views[0].cam.depth_range, upscale=bad)


def test_predict_upscale_at_edges_merges_a_plain_and_an_enlarged_prediction(plane_scene, monkeypatch):
    """upscale_at="edges": the enlarged prediction's maps and stages 2–3 on the plain depth's edge mask, the plain
    one's elsewhere; stage 1 and the plane counts are the plain forward's."""
    from ramvsnet import predictor as predictor_module

    scene, images, k, e = _views(plane_scene, [0, scene_sources(plane_scene)])
    predictor = ramvsnet.load("ramvsnet")
    depth_range = scene.views[0].cam.depth_range
    plain = predictor.predict(images, k, e, depth_range, precision="fp32")
    enlarged = predictor.predict(images, k, e, depth_range, precision="fp32", upscale=2)
    mask = np.zeros(plain.depth.shape, bool)
    mask[:, : plain.depth.shape[1] // 2] = True  # the plane has no edges: a mask that takes from both
    monkeypatch.setattr(predictor_module, "depth_edges", lambda depth: mask)
    merged = predictor.predict(images, k, e, depth_range, precision="fp32", upscale=2, upscale_at="edges")
    np.testing.assert_array_equal(merged.depth, np.where(mask, enlarged.depth, plain.depth))
    np.testing.assert_array_equal(merged.confidence, np.where(mask, enlarged.confidence, plain.confidence))
    np.testing.assert_array_equal(merged.kept_mass, np.where(mask, enlarged.kept_mass, plain.kept_mass))
    assert merged.planes == plain.planes
    np.testing.assert_array_equal(merged.stages[0].prob, plain.stages[0].prob)
    for index, stride in ((1, 2), (2, 1)):
        on_grid = mask[::stride, ::stride]
        np.testing.assert_array_equal(merged.stages[index].depth, np.where(on_grid, enlarged.stages[index].depth,
                                                                           plain.stages[index].depth))
        np.testing.assert_array_equal(merged.stages[index].prob, np.where(on_grid, enlarged.stages[index].prob,
                                                                          plain.stages[index].prob))
    for bad, upscale in (("edge", 2), ("edges", 1), (None, 2)):
        with pytest.raises(InputError, match="upscale_at"):
            predictor.predict(images, k, e, depth_range, upscale=upscale, upscale_at=bad)


def scene_sources(root):
    scene = load_scene_folder(root)
    return scene.pairs[0][0][0]


def test_predict_pads_any_size_and_refuses_bad_input(plane_scene):
    scene, images, k, e = _views(plane_scene, [0, scene_sources(plane_scene)])
    cropped = images[:, :50, :70]
    pred = ramvsnet.load("casmvsnet").predict(cropped, k, e, scene.views[0].cam.depth_range, planes="16,8,4")
    assert pred.depth.shape == (50, 70) and pred.kept_mass is None and pred.planes == (16, 8, 4)
    with pytest.raises(InputError, match="intrinsics"):
        ramvsnet.load("casmvsnet").predict(images, k[:1], e, (1.0, 2.0))
    with pytest.raises(InputError, match="images"):
        ramvsnet.load("casmvsnet").predict(images[0], k, e, (1.0, 2.0))
