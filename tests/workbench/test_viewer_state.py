"""The workbench's view-model without a server: θ re-fusion, click → pixel, curves, slices, statistics, points."""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.evaluation.stage_depth import gt_outside_window, stage_depth_metrics
from ramvsnet.geometry.projection import backproject, camera_to_world
from ramvsnet.inference.run_folder import RunFolder, StageVolumes, write_volumes
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.fusion import theta_fusion
from ramvsnet.models.weights import save_weights
from ramvsnet.regions import BOUNDARY, TEXTURELESS
from tests.scene_factory import write_plane_scene
from workbench.viewer.picking import FrustumPlane, frustum_fov_aspect, frustum_plane_depth, pixel_from_click
from workbench.viewer.run_data import RunData, load_run_data
from workbench.viewer.state import (
    HIDDEN_COLORS,
    NO_GT_COLOR,
    REGION_NAMES,
    SEEN_COLOR,
    WINDOW_MISS_COLOR,
    ColorMode,
    RunViewer,
    colorize,
    occlusion_colours,
    plane_index_of_depth,
    region_labels,
    region_statistics,
    subsample_pixels,
    window_colours,
)

HEIGHT, WIDTH = 48, 64


def make_run(root: Path, model: str = "ramvsnet", volumes: bool = True) -> Path:
    """A real run folder: plane scene (with region masks) → tiny untrained model → ``ramvsnet infer``."""
    scene = root / "scene"
    if not scene.exists():
        write_plane_scene(scene, num_views=3, height=HEIGHT, width=WIDTH, regions=True)
    torch.manual_seed(0)
    config = ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4)) if model == "ramvsnet" else \
        ModelConfig.casmvsnet(num_hypotheses=(8, 4, 4))
    weights = root / f"{model}.safetensors"
    save_weights(CascadeMVSNet(config), weights, {})
    out = root / f"run_{model}"
    if not out.exists():
        argv = ["infer", str(scene), "--out", str(out), "--weights", str(weights), "--views", "3", "--quiet"]
        assert main(argv + ["--save-volumes"]) == 0
    if volumes:
        return out
    novol = root / f"run_{model}_novol"  # the same run as `infer` without --save-volumes writes it
    shutil.copytree(out, novol, ignore=shutil.ignore_patterns("volumes"), dirs_exist_ok=True)
    return novol


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run(tmp_path_factory.mktemp("viewer"))


def skewed(data: RunData, seed: int = 0) -> RunData:
    """The run with random (but valid) last-stage volumes: an untrained network's are nearly uniform, so θ would
    change nothing; these make θ matter (prob a softmax, sdf in (−1, 1), hypotheses unchanged)."""
    original = data.volumes_of

    def volumes_of(view_id: int) -> list[StageVolumes]:
        stages = original(view_id)
        rng = np.random.default_rng(seed + view_id)
        last = stages[-1]
        logits = rng.normal(scale=2.0, size=last.prob.shape)
        prob = np.exp(logits) / np.exp(logits).sum(0, keepdims=True)
        sdf = np.tanh(rng.normal(scale=0.5, size=last.prob.shape))
        return [*stages[:-1], StageVolumes(prob.astype(np.float32), sdf.astype(np.float32), last.hypotheses)]

    return dataclasses.replace(data, volumes_of=volumes_of)


@pytest.fixture(scope="module")
def viewer(run_path: Path) -> RunViewer:
    return RunViewer(load_run_data(run_path))


@pytest.fixture(scope="module")
def skewed_viewer(run_path: Path) -> RunViewer:
    return RunViewer(skewed(load_run_data(run_path)))


def test_loads_run_with_gt_and_regions(viewer: RunViewer) -> None:
    assert viewer.view_ids == [0, 1, 2]
    view = viewer.view(0)
    assert view.size == (HEIGHT, WIDTH) and view.image.shape == (HEIGHT, WIDTH, 3)
    assert view.gt_depth is not None and (view.gt_depth > 0).all()
    assert view.textureless is not None and view.boundary is not None
    assert [s.shape for s in viewer.stages(0)] == [(8, 12, 16), (4, 24, 32), (4, 48, 64)]
    assert [viewer.stride(0, s) for s in (1, 2, 3)] == [4, 2, 1]


@pytest.mark.parametrize("theta", [0.02, 0.1, 0.37, 1.0])
def test_theta_refusion_equals_theta_fusion(viewer: RunViewer, run_path: Path, theta: float) -> None:
    stages = RunFolder.open(run_path).read_volumes(1)
    for index, stage in enumerate(stages, start=1):
        expected = theta_fusion(*(torch.from_numpy(a)[None] for a in (stage.prob, stage.sdf, stage.hypotheses)),
                                theta)[0].numpy()
        np.testing.assert_allclose(viewer.depth(1, index, theta), expected, rtol=1e-6)


def test_recorded_theta_reproduces_stored_depth(viewer: RunViewer) -> None:
    np.testing.assert_allclose(viewer.depth(0, 3, viewer.data.theta), viewer.view(0).depth, rtol=2e-4)


def test_theta_changes_depth(skewed_viewer: RunViewer) -> None:
    stage = skewed_viewer.stages(0)[-1]
    for theta in (0.05, 0.3):
        expected = theta_fusion(stage.prob[None], stage.sdf[None], stage.hypotheses[None], theta)[0].numpy()
        np.testing.assert_allclose(skewed_viewer.depth(0, 3, theta), expected, rtol=1e-6)
    assert np.abs(skewed_viewer.depth(0, 3, 0.05) - skewed_viewer.depth(0, 3, 1.0)).max() > 1e-3


def test_cloud_backprojects_like_the_geometry_package(viewer: RunViewer) -> None:
    depth = viewer.depth(2, 3, 0.3)
    cloud = viewer.cloud(2, 3, depth, 0.0, ColorMode.RGB, None)
    view = viewer.view(2)
    cam = backproject(torch.from_numpy(depth)[None].double(), torch.from_numpy(view.intrinsic)[None])
    world = camera_to_world(cam.reshape(1, 3, -1), torch.from_numpy(view.extrinsic)[None])[0].T.numpy()
    valid = np.flatnonzero(depth.reshape(-1) > 0)
    np.testing.assert_array_equal(cloud.pixels, valid)
    np.testing.assert_allclose(cloud.points, world[valid], rtol=1e-5, atol=1e-3)
    np.testing.assert_array_equal(cloud.colors, view.image.reshape(-1, 3)[valid])
    # a confidence threshold removes exactly the pixels below it
    threshold = float(np.median(view.confidence))
    kept = viewer.cloud(2, 3, depth, threshold, ColorMode.RGB, None)
    np.testing.assert_array_equal(kept.pixels, np.flatnonzero((depth > 0) & (view.confidence >= threshold)))


def test_stage_cloud_uses_stage_intrinsics(viewer: RunViewer) -> None:
    """A stage-1 point at stage pixel (j, i) lies on the full-resolution ray of pixel (4j, 4i)."""
    depth = viewer.depth(0, 1, 0.5)
    cloud = viewer.cloud(0, 1, depth, 0.0, ColorMode.RGB, None)
    view = viewer.view(0)
    cam = (view.extrinsic[:3, :3] @ cloud.points.T.astype(np.float64) + view.extrinsic[:3, 3:4])
    uv = (view.intrinsic @ cam)[:2] / cam[2]
    w1 = depth.shape[1]
    np.testing.assert_allclose(uv[0], 4 * (cloud.pixels % w1), atol=1e-3)
    np.testing.assert_allclose(uv[1], 4 * (cloud.pixels // w1), atol=1e-3)
    np.testing.assert_allclose(cam[2], depth.reshape(-1)[cloud.pixels], rtol=1e-5)


def test_curves_have_every_stage_at_the_pixel(viewer: RunViewer) -> None:
    u, v, theta = 37.0, 21.0, 0.2
    curves = viewer.curves(1, u, v, theta)
    assert [len(c.prob) for c in curves] == [8, 4, 4]
    assert [c.pixel for c in curves] == [(9, 5), (18, 10), (37, 21)]  # round(u / stride), round(v / stride)
    for curve, stage in zip(curves, viewer.stages(1)):
        su, sv = curve.pixel
        np.testing.assert_array_equal(curve.prob, stage.prob[:, sv, su].numpy())
        np.testing.assert_array_equal(curve.sdf, stage.sdf[:, sv, su].numpy())
        np.testing.assert_array_equal(curve.hypotheses, stage.hypotheses[:, sv, su].numpy())
    for index, curve in enumerate(curves, start=1):
        su, sv = curve.pixel
        assert curve.depth == pytest.approx(float(viewer.depth(1, index, theta)[sv, su]), rel=1e-6)
    assert viewer.gt_at(1, u, v) == pytest.approx(float(viewer.view(1).gt_depth[21, 37]))


def test_plane_and_slices_have_the_right_shapes(viewer: RunViewer) -> None:
    prob, sdf = viewer.plane(0, 2, 3)
    assert prob.shape == sdf.shape == (24, 32)
    np.testing.assert_array_equal(prob, viewer.stages(0)[1].prob[3].numpy())
    row = viewer.volume_slice(0, 2, "row", 7, 0.1)
    assert row.prob.shape == row.sdf.shape == row.hypotheses.shape == (4, 32)
    assert row.depth.shape == row.depth_index.shape == row.gt_depth.shape == (32,)
    np.testing.assert_array_equal(row.prob, viewer.stages(0)[1].prob[:, 7, :].numpy())
    np.testing.assert_array_equal(row.gt_depth, viewer.view(0).gt_depth[::2, ::2][7])
    column = viewer.volume_slice(0, 3, "column", 5, 0.1)
    assert column.prob.shape == (4, 48) and column.depth.shape == (48,)
    np.testing.assert_allclose(column.depth, viewer.depth(0, 3, 0.1)[:, 5])
    with pytest.raises(ValueError):
        viewer.volume_slice(0, 3, "diagonal", 0, 0.1)


def test_plane_index_of_depth_matches_interpolation() -> None:
    rng = np.random.default_rng(0)
    hyp = np.sort(rng.uniform(500, 700, size=(6, 50)), axis=0)
    depth = rng.uniform(480, 720, size=50)
    index = plane_index_of_depth(hyp, depth)
    for n in range(50):
        if hyp[0, n] <= depth[n] <= hyp[-1, n]:
            assert index[n] == pytest.approx(np.interp(depth[n], hyp[:, n], np.arange(6)), abs=1e-5)
        else:
            assert np.isnan(index[n])
    assert np.isnan(plane_index_of_depth(hyp[:, :1], np.zeros(1))[0])


def test_region_statistics_match_numpy() -> None:
    rng = np.random.default_rng(1)
    error = rng.exponential(2.0, size=(20, 30)).astype(np.float32)
    error[rng.random((20, 30)) < 0.2] = np.nan
    textureless = rng.random((20, 30)) < 0.3
    boundary = rng.random((20, 30)) < 0.2
    labels = region_labels(textureless, boundary, (20, 30))
    assert (labels[boundary] == BOUNDARY.id).all() and (labels[textureless & ~boundary] == TEXTURELESS.id).all()
    stats = {s.region: s for s in region_statistics(error, labels, threshold=3.0)}
    assert list(stats) == ["all", *REGION_NAMES]
    masks = {"all": np.ones_like(boundary), "other": ~textureless & ~boundary, "textureless": textureless & ~boundary,
             "boundary": boundary}
    for name, mask in masks.items():
        values = error[mask & np.isfinite(error)]
        assert stats[name].pixels == values.size
        assert stats[name].mean_error == pytest.approx(values.mean(), rel=1e-5)
        assert stats[name].median_error == pytest.approx(np.median(values), rel=1e-5)
        assert stats[name].outlier_fraction == pytest.approx((values > 3.0).mean())


def test_view_region_stats_use_gt(viewer: RunViewer) -> None:
    depth = viewer.depth(0, 3, 0.1)
    stats = viewer.region_stats(0, depth, 5.0)
    expected = np.abs(depth - viewer.view(0).gt_depth)
    assert stats[0].pixels == depth.size
    assert stats[0].mean_error == pytest.approx(float(expected.mean()), rel=1e-5)


def test_colorize_marks_outliers_and_regions() -> None:
    image = np.zeros((2, 3, 3), np.uint8)
    error = np.array([[0.0, 5.0, np.nan], [1.0, 0.5, 9.0]], np.float32)
    labels = np.array([[0, 1, 2], [0, 0, 1]], np.uint8)
    pixels = np.arange(6)
    colors = colorize(ColorMode.REGION, pixels, image, np.ones((2, 3), np.float32), error, labels, 2.0)
    red = np.array([255, 0, 40])
    assert (colors[[1, 5]] == red).all() and not (colors[[0, 2, 3, 4]] == red).all(axis=1).any()
    assert (colors[2] != colors[0]).any()  # boundary vs other
    rgb = colorize(ColorMode.RGB, pixels, image, np.ones((2, 3), np.float32), None, labels, 2.0)
    assert (rgb == 0).all()  # no GT: no outliers


def test_occlusion_colours_and_statistics() -> None:
    hidden = np.array([-1, 0, 1, 2, 4, 7], np.int16)
    colors = occlusion_colours(hidden, sources=4)
    assert (colors[0] == NO_GT_COLOR).all() and (colors[1] == SEEN_COLOR).all()
    assert (colors[2] == HIDDEN_COLORS[0]).all() and (colors[4] == HIDDEN_COLORS[1]).all()
    assert (colors[5] == colors[4]).all()  # clipped at the source count
    between = colors[3].astype(float)  # 2 of 4: a third of the way from yellow to purple
    np.testing.assert_allclose(between, HIDDEN_COLORS[0] + (HIDDEN_COLORS[1] - HIDDEN_COLORS[0]) / 3, atol=0.5)
    image = np.zeros((2, 3, 3), np.uint8)
    grid = hidden.reshape(2, 3)
    shown = colorize(ColorMode.OCCLUSION, np.arange(6), image, np.ones((2, 3), np.float32), None,
                     np.zeros((2, 3), np.uint8), hidden=grid, sources=4)
    np.testing.assert_array_equal(shown, colors)
    no_map = colorize(ColorMode.OCCLUSION, np.arange(6), image, np.ones((2, 3), np.float32), None,
                      np.zeros((2, 3), np.uint8))
    assert (no_map == 128).all()
    error = np.arange(6, dtype=np.float32).reshape(2, 3)
    stats = {st.region: st for st in region_statistics(error, np.zeros((2, 3), np.uint8), 3.0, grid)}
    assert list(stats)[-2:] == ["occluded", "unoccluded"]
    assert stats["occluded"].pixels == 4 and stats["occluded"].mean_error == pytest.approx((2 + 3 + 4 + 5) / 4)
    assert stats["unoccluded"].pixels == 1 and stats["unoccluded"].mean_error == 1.0


def test_view_knows_what_its_sources_hide(viewer: RunViewer) -> None:
    view = viewer.view(0)  # every view of the plane scene has GT: the counts are there, over N − 1 = 2 sources
    hidden, sources = viewer.occlusion(0)
    assert sources == 2 and hidden is not None and hidden.shape == view.size
    assert (hidden == 0).all()  # a plane hides nothing from anyone
    assert viewer.occlusion(0)[0] is hidden  # computed once
    names = [st.region for st in viewer.region_stats(0, viewer.depth(0, 3, 0.1), 5.0)]
    assert names[-2:] == ["occluded", "unoccluded"]
    cloud = viewer.stored_cloud(0, 0.0, ColorMode.OCCLUSION, None)
    assert len(cloud.colors) and (cloud.colors == SEEN_COLOR).all()


def test_window_colours() -> None:
    image = np.array([[10, 20, 30], [200, 101, 7], [255, 255, 255]], np.uint8)
    colors = window_colours(np.array([False, True, False]), image)
    np.testing.assert_array_equal(colors[[0, 2]], image[[0, 2]] // 2)  # inside the window: the image, halved
    assert (colors[1] == WINDOW_MISS_COLOR).all()
    shown = colorize(ColorMode.WINDOW, np.array([2, 0]), image.reshape(1, 3, 3), np.ones((1, 3), np.float32), None,
                     np.zeros((1, 3), np.uint8), missed=np.array([[False, True, True]]))
    np.testing.assert_array_equal(shown, [WINDOW_MISS_COLOR, image[0] // 2])
    no_map = colorize(ColorMode.WINDOW, np.arange(3), image.reshape(1, 3, 3), np.ones((1, 3), np.float32), None,
                      np.zeros((1, 3), np.uint8))
    assert (no_map == 128).all()
    error = np.array([[9.0, 9.0, 0.0]], np.float32)  # outliers at pixels 0 and 1: red only where GT was in the window
    red = colorize(ColorMode.WINDOW, np.arange(3), image.reshape(1, 3, 3), np.ones((1, 3), np.float32), error,
                   np.zeros((1, 3), np.uint8), outlier_threshold=1.0, missed=np.array([[False, True, False]]))
    np.testing.assert_array_equal(red, [[255, 0, 40], WINDOW_MISS_COLOR, image[2] // 2])


def test_window_mode_and_figures_match_eval(run_path: Path, tmp_path: Path) -> None:
    """Stage 2's window moved far behind GT on the left half of view 0: the window colour mode paints exactly the
    pixels whose GT it misses cyan, and the viewer's per-stage figures equal ``eval``'s stages block for that view
    (a second copy keeps only view 0's volumes, which eval then scores alone)."""
    run = tmp_path / "run"
    shutil.copytree(run_path, run)
    stages = RunFolder.open(run).read_volumes(0)
    moved = stages[1].hypotheses.copy()
    moved[:, :, : moved.shape[2] // 2] += 1000.0
    stages[1] = StageVolumes(stages[1].prob, stages[1].sdf, moved)
    write_volumes(RunFolder.open(run).volumes_path(0), stages)
    alone = tmp_path / "alone"  # for eval: view 0's volumes only
    shutil.copytree(run, alone)
    for view in (1, 2):
        RunFolder.open(alone).volumes_path(view).unlink()
    viewer = RunViewer(load_run_data(run))
    missed = viewer.window_missed(0, 2)
    gt = viewer.stage_map(0, 2, viewer.view(0).gt_depth)
    hypotheses = viewer.stages(0)[1].hypotheses.numpy()
    np.testing.assert_array_equal(missed, gt_outside_window(gt, hypotheses[0], hypotheses[-1]))
    assert missed[:, : moved.shape[2] // 2].all()  # every left-half pixel has GT, and the moved window misses it
    depth = viewer.depth(0, 2, 1.0)
    cloud = viewer.cloud(0, 2, depth, 0.0, ColorMode.WINDOW, None)
    cyan = (cloud.colors == WINDOW_MISS_COLOR).all(axis=1)
    np.testing.assert_array_equal(cyan, missed.reshape(-1)[cloud.pixels])
    image = viewer.stage_map(0, 2, viewer.view(0).image).reshape(-1, 3)[cloud.pixels]
    np.testing.assert_array_equal(cloud.colors[~cyan], image[~cyan] // 2)

    stored = viewer.view(0).depth
    figures = viewer.window_stats(0, stored)
    expected = stage_depth_metrics([(RunFolder.open(alone), load_scene_folder(run_path.parent / "scene"))])
    assert figures is not None and expected is not None and len(figures) == len(expected) == 3
    for mine, theirs in zip(figures, expected):
        assert mine.stage == theirs.stage
        assert mine.gt_in_window == pytest.approx(theirs.gt_in_window, abs=1e-12)
        assert mine.error_share_outside == pytest.approx(theirs.error_share_outside, rel=1e-6)  # eval: float32 errors
    assert figures[1].gt_in_window <= 0.5 and 0.0 < figures[1].error_share_outside < 1.0  # left half: missed


def test_other_views_show_the_window_mode_without_loading_their_volumes(run_path: Path) -> None:
    """The other views' points in the window mode take each view's window from its hypotheses alone
    (RunData.window_of), not from its whole volumes; the masks equal those from the volumes."""
    data = load_run_data(run_path)
    loaded: list[int] = []

    def volumes_of(view_id: int) -> list[StageVolumes]:
        loaded.append(view_id)
        return data.volumes_of(view_id)

    viewer = RunViewer(dataclasses.replace(data, volumes_of=volumes_of))
    clouds = [viewer.stored_cloud(v, 0.0, ColorMode.WINDOW, None) for v in (1, 2)]
    assert loaded == [] and all(len(c.colors) for c in clouds)
    reference = RunViewer(data)
    for view in (1, 2):
        hypotheses = reference.stages(view)[2].hypotheses.numpy()
        gt = reference.stage_map(view, 3, reference.view(view).gt_depth)
        np.testing.assert_array_equal(viewer.window_missed(view, 3), gt_outside_window(gt, hypotheses[0],
                                                                                        hypotheses[-1]))
    assert loaded == []


def test_window_figures_need_gt_and_volumes(run_path: Path, tmp_path: Path) -> None:
    plain = RunViewer(load_run_data(make_run(run_path.parent, volumes=False)))
    assert plain.window_stats(0, plain.view(0).depth) is None and plain.window_missed(0, 3) is None


def _random_rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_frustum_plane_depth_follows_viser_volume_normalisation() -> None:
    fov, aspect, scale = 0.9, 1.4, 2.5
    z = frustum_plane_depth(fov, aspect, scale)
    half_h = math.tan(fov / 2) * z
    assert (aspect * half_h) * half_h * z / 3.0 == pytest.approx(scale ** 3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_click_ray_hits_the_projected_pixel(seed: int) -> None:
    height, width = 48, 64
    k = np.array([[70.0, 0, (width - 1) / 2], [0, 75.0, (height - 1) / 2], [0, 0, 1]])  # centred principal point
    rot_c2w = _random_rotation(seed)
    center = np.array([10.0, -5.0, 3.0])
    fov, aspect = frustum_fov_aspect(k, (height, width))
    plane = FrustumPlane(rotation=rot_c2w, position=center, fov=fov, aspect=aspect,
                         plane_depth=frustum_plane_depth(fov, aspect, 0.7), size=(height, width))
    rng = np.random.default_rng(seed)
    for _ in range(5):
        u, v = rng.uniform(0, width - 1), rng.uniform(0, height - 1)
        on_plane = center + rot_c2w @ (plane.plane_depth * np.linalg.inv(k) @ np.array([u, v, 1.0]))
        origin = center + rot_c2w @ np.array([0.3, -0.2, -2.0]) + rng.normal(size=3) * 0.2  # viewer behind
        hit = pixel_from_click(origin, (on_plane - origin) * 3.0, plane)
        assert hit is not None
        assert hit == pytest.approx((u, v), abs=1e-6)
        # the viewer's projection of the same world point with K agrees (pinhole check of the drawn image)
        cam = rot_c2w.T @ (on_plane - center)
        assert (k @ cam / cam[2])[:2] == pytest.approx((u, v), abs=1e-6)
    # rays that miss: pointing away, and passing beside the image
    assert pixel_from_click(center - rot_c2w[:, 2], -rot_c2w[:, 2], plane) is None
    beside = center + rot_c2w @ np.array([5.0, 0.0, plane.plane_depth])
    assert pixel_from_click(center, beside - center, plane) is None


def test_run_without_volumes_loads_with_the_stored_depth_and_a_note(run_path: Path) -> None:
    novol = make_run(run_path.parent, volumes=False)
    data = load_run_data(novol)
    assert not data.has_volumes and not data.has_distance and data.layouts == {}
    assert f"ramvsnet infer {run_path.parent / 'scene'} --out {novol} --save-volumes" in data.volumes_note
    viewer = RunViewer(data)
    assert viewer.num_stages(0) == 1 and viewer.stage_shapes(0) == [(0, HEIGHT, WIDTH)]
    np.testing.assert_array_equal(viewer.depth(0, 1, 0.3), data.view(0).depth)  # every θ: the stored map
    assert viewer.kept_mass(0, 1, 0.3) is None and viewer.curves(0, 3.0, 4.0, 0.3) == []
    assert viewer.theta_sweep(0) is None and not viewer.has_distance(0)
    assert viewer.cloud(0, 1, viewer.depth(0, 1, 0.3), 0.0, ColorMode.RGB, None).points.shape == (HEIGHT * WIDTH, 3)
    with pytest.raises(ValueError, match="--save-volumes"):
        viewer.stages(0)


def test_run_missing_one_views_volumes_is_refused(run_path: Path, tmp_path: Path) -> None:
    partial = tmp_path / "partial"
    shutil.copytree(run_path, partial)
    (partial / "volumes" / "00000001.npz").unlink()
    with pytest.raises(InputError):
        load_run_data(partial)


def test_casmvsnet_run_uses_plain_expectation(run_path: Path) -> None:
    cas = RunViewer(load_run_data(make_run(run_path.parent, model="casmvsnet")))
    stage = cas.stages(0)[-1]
    assert stage.sdf is None
    expected = (stage.prob * stage.hypotheses).sum(0) / stage.prob.sum(0)
    np.testing.assert_allclose(cas.depth(0, 3, 0.1), expected.numpy(), rtol=1e-6)
    assert all(c.sdf is None for c in cas.curves(0, 3.0, 4.0, 0.1))
    assert cas.volume_slice(0, 3, "row", 0, 0.1).sdf is None


def test_stored_clouds_never_reload_evicted_volumes_and_thin_before_backprojection(run_path: Path) -> None:
    """The other views' layer needs only each view's stage shapes: after one read per view, no volume file is
    read again, however small the cache; ``fraction`` keeps the same pixels as thinning the full cloud would."""
    data = load_run_data(run_path)
    reads: list[int] = []
    original = data.volumes_of

    def counting(view_id: int) -> list[StageVolumes]:
        reads.append(view_id)
        return original(view_id)

    viewer = RunViewer(dataclasses.replace(data, volumes_of=counting), cache_views=1)
    full = [viewer.stored_cloud(v, 0.0, ColorMode.RGB, None) for v in (0, 1, 2)]
    before = len(reads)
    for _ in range(3):
        thinned = [viewer.stored_cloud(v, 0.0, ColorMode.CONFIDENCE, None, fraction=0.3) for v in (0, 1, 2)]
    assert len(reads) == before == 0  # the shapes come from the volume headers read at load (RunData.layouts)
    for view_id, (whole, part) in enumerate(zip(full, thinned)):
        keep = subsample_pixels(whole.pixels, view_id, 0.3)
        np.testing.assert_array_equal(part.pixels, whole.pixels[keep])
        np.testing.assert_allclose(part.points, whole.points[keep])
        assert 0.2 < keep.mean() < 0.4
