"""``ramvsnet import colmap``: a synthetic scene through a COLMAP model (binary and text) and back; bad input;
``eval``'s sfm block."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.data.transforms import resize_nearest
from ramvsnet.evaluation.sfm_metrics import sample_nearest, scene_to_run_pixels
from ramvsnet.geometry.projection import scale_intrinsics_for_resize
from ramvsnet.importers.colmap import pair_scores
from ramvsnet.inference.run_folder import RunInfo
from ramvsnet.io.cam_file import CamFile, read_cam_file, write_cam_file
from ramvsnet.io.images import read_image, write_image
from ramvsnet.io.pair_file import read_pair_file, write_pair_file
from ramvsnet.io.pfm import write_pfm
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import write_scene
from ramvsnet.synth.view_selection import view_selection_scores
from tests.importers.colmap_model import ColmapScene, write_colmap_model

CONFIG = SynthConfig(views=6, height=64, width=96, lightings=1, seed=3)
#: The common crop of the perturbed images (view 3 lost a column; the padded views are cut back to 64 rows).
CROP = (64, 95)


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scene(tmp_path_factory.mktemp("synth") / "scene", CONFIG)


def _import(colmap: ColmapScene, out: Path, *extra: str) -> int:
    return main(["import", "colmap", str(colmap.model), "--images", str(colmap.images), "--out", str(out),
                 "--quiet", *extra])


def _expected_intrinsic(colmap: ColmapScene, view: int, size: tuple[int, int]) -> tuple[np.ndarray, int, int]:
    """K of synthetic ``view`` after the documented centred crop to CROP and the resize to ``size``; the crop's
    (top, left) in the perturbed image."""
    h, w = colmap.sizes[view]
    top, left = (h - CROP[0]) // 2, (w - CROP[1]) // 2
    k = colmap.cams[view].intrinsic.copy()
    k[1, 2] += colmap.pad_top[view] - top
    k[0, 2] -= left
    sy, sx = size[0] / CROP[0], size[1] / CROP[1]
    expected = np.array([[sx * k[0, 0], 0.0, sx * (k[0, 2] + 0.5) - 0.5],
                         [0.0, sy * k[1, 1], sy * (k[1, 2] + 0.5) - 0.5], [0.0, 0.0, 1.0]])
    return expected, top, left


def _cropped_depth(colmap: ColmapScene, view: int) -> np.ndarray:
    """The synthetic GT depth on the grid of the imported (cropped, unresized) image."""
    depth = colmap.depths[view]
    top_pad = colmap.pad_top[view]
    bottom = 1 if view == 2 else 0
    padded = np.concatenate([depth[:1]] * top_pad + [depth] + [depth[-1:]] * bottom, axis=0)
    h, w = colmap.sizes[view]
    top, left = (h - CROP[0]) // 2, (w - CROP[1]) // 2
    return padded[top:top + CROP[0], left:left + CROP[1]]


@pytest.mark.parametrize(("text", "max_size"), [(False, None), (True, 48)])
def test_round_trip(synth: Path, tmp_path: Path, text: bool, max_size: int | None) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=text)
    out = tmp_path / "imported"
    extra = [] if max_size is None else ["--max-size", str(max_size)]
    assert _import(colmap, out, *extra) == 0
    scene = load_scene_folder(out)
    size = CROP if max_size is None else (round(CROP[0] * max_size / CROP[1]), max_size)
    assert scene.image_size == size
    info = json.loads((out / "scene.json").read_text())
    assert info["generator"] == "colmap import"
    assert info["camera_models"] == ["PINHOLE", "SIMPLE_PINHOLE"]
    assert info["source"]["format"] == ("text" if text else "binary")
    original_pairs = read_pair_file(synth / "pair.txt")
    imported_pairs = read_pair_file(out / "pair.txt")
    for new_id, view in enumerate(colmap.order):
        assert info["names"][colmap.names[view]] == f"{new_id:08d}"
        cam = read_cam_file(out / "cams" / f"{new_id:08d}_cam.txt")
        expected, top, left = _expected_intrinsic(colmap, view, size)
        np.testing.assert_allclose(cam.intrinsic, expected, atol=1e-6)
        np.testing.assert_allclose(cam.extrinsic, colmap.cams[view].extrinsic, atol=1e-6)
        assert cam.depth_num == 192
        # the depth range covers the view's GT depths
        gt = _cropped_depth(colmap, view)
        gt = gt[gt > 0]
        assert np.mean((gt >= cam.depth_min) & (gt <= cam.depth_end)) >= 0.99
        # best imported source is one of synth's top three
        best = colmap.order[imported_pairs[new_id][0][0]]
        assert best in [source for source, _ in original_pairs[view][:3]]
        # sfm points: (u, v, depth) back-project onto an SfM point, and agree with the GT depth there
        uvd = np.load(out / "sfm" / f"{new_id:08d}.npy")
        assert uvd.dtype == np.float32 and uvd.ndim == 2 and uvd.shape[1] == 3 and len(uvd) > 20
        assert np.all((uvd[:, 0] >= -0.5) & (uvd[:, 0] <= size[1] - 0.5))
        assert np.all((uvd[:, 1] >= -0.5) & (uvd[:, 1] <= size[0] - 0.5))
        ray = np.linalg.inv(cam.intrinsic) @ np.stack([uvd[:, 0], uvd[:, 1], np.ones(len(uvd))]).astype(np.float64)
        world = (cam.extrinsic[:3, :3].T @ (ray * uvd[:, 2] - cam.extrinsic[:3, 3:4])).T
        nearest = np.min(np.linalg.norm(world[:, None, :] - colmap.points[None, :, :], axis=2), axis=1)
        assert np.max(nearest) < 1e-3 * float(uvd[:, 2].max())
        if max_size is None:  # pixels: exactly the crop of the perturbed image
            image = read_image(colmap.images / colmap.names[view])
            np.testing.assert_array_equal(read_image(scene.views[new_id].image_path),
                                          image[top:top + CROP[0], left:left + CROP[1]])
            rows, cols = np.rint(uvd[:, 1]).astype(int), np.rint(uvd[:, 0]).astype(int)
            depth_at = _cropped_depth(colmap, view)[rows, cols]
            assert np.median(np.abs(depth_at - uvd[:, 2]) / uvd[:, 2]) < 0.01


def test_pair_scores_match_synth_dense_score() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3)) * 10
    centres = rng.normal(size=(5, 3)) * 30 + np.array([0, 0, 100])
    visibility = rng.random((5, 50)) < 0.6
    view, point = np.nonzero(visibility)
    np.testing.assert_allclose(pair_scores(points, view, point, centres),
                               view_selection_scores(points, visibility, centres), rtol=1e-10, atol=1e-12)


def _expect_refusal(tmp_path: Path, colmap: ColmapScene, capsys: pytest.CaptureFixture[str], *words: str) -> str:
    out = tmp_path / "refused"
    capsys.readouterr()
    assert _import(colmap, out) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in words:
        assert word in err, err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left behind
    return err


@pytest.mark.parametrize("text", [False, True])
def test_missing_model_file(synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], text: bool) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=text)
    (colmap.model / f"points3D.{'txt' if text else 'bin'}").unlink()
    _expect_refusal(tmp_path, colmap, capsys, "points3D.bin", "points3D")


def test_missing_image(synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=False)
    (colmap.images / "charlie.png").unlink()
    _expect_refusal(tmp_path, colmap, capsys, "images.bin", "'charlie.png'", "not found")


def test_view_without_sfm_points(synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=True, blind_view=4)
    _expect_refusal(tmp_path, colmap, capsys, "images.txt", "'echo.png'", "observes no SfM point")


def test_distorted_camera_model(synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=False, camera_model="OPENCV")
    _expect_refusal(tmp_path, colmap, capsys, "cameras.bin", "camera", "OPENCV", "--undistort", "image_undistorter")


def _resampled_into(image: np.ndarray, k_image: np.ndarray, k_target: np.ndarray, size: tuple[int, int]
                    ) -> tuple[np.ndarray, np.ndarray]:
    """``image`` (pinhole K ``k_image``) seen through a pinhole camera of the same pose with ``k_target`` and
    ``size``, bilinear; and the mask of target pixels that sample inside ``image`` (a pixel from its border)."""
    import cv2

    h, w = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pix = k_image @ np.linalg.inv(k_target) @ np.stack([u.ravel(), v.ravel(), np.ones(h * w)])
    map_u, map_v = (pix[0] / pix[2]).reshape(h, w), (pix[1] / pix[2]).reshape(h, w)
    inside = (map_u >= 1) & (map_u <= image.shape[1] - 2) & (map_v >= 1) & (map_v <= image.shape[0] - 2)
    out = cv2.remap(image.astype(np.float32), map_u.astype(np.float32), map_v.astype(np.float32), cv2.INTER_LINEAR)
    return out, inside


def _error(image: np.ndarray, k_image: np.ndarray, k_target: np.ndarray, truth: np.ndarray) -> float:
    """Mean absolute difference (grey levels) between ``truth`` (pinhole ``k_target``) and ``image`` (pinhole
    ``k_image``, same pose) seen through ``k_target``."""
    seen, inside = _resampled_into(image, k_image, k_target, truth.shape[:2])
    assert inside.mean() > 0.6  # the undistorter keeps only valid pixels, the import a common crop
    return float(np.abs(seen - truth)[inside].mean())


def _nudged(k: np.ndarray) -> list[np.ndarray]:
    """``k`` with its principal point moved half a pixel either way in u and v, and its focal lengths ±1 % (half a
    pixel at the border of these views): a camera that is wrong by that much."""
    nudged = []
    for row, step in ((0, 0.5), (0, -0.5), (1, 0.5), (1, -0.5)):
        moved = k.copy()
        moved[row, 2] += step
        nudged.append(moved)
    for factor in (1.01, 0.99):
        scaled = k.copy()
        scaled[0, 0] *= factor
        scaled[1, 1] *= factor
        nudged.append(scaled)
    return nudged


def test_undistort_imports_a_distorted_capture(synth: Path, tmp_path: Path) -> None:
    """A SIMPLE_RADIAL model (k = 0.3: about 3 px at the corners of these 64×96 views) with images rendered
    through that lens, imported with --undistort: each imported image, seen through the synthetic view's own
    pinhole camera, matches the synthetic image better than with that camera moved by half a pixel or scaled by
    1 %, and far better than the distorted file read as if it were pinhole; the SfM points land on the GT surface."""
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=False, radial_distortion=0.3)
    out = tmp_path / "imported"
    assert _import(colmap, out, "--undistort") == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # the undistorted copy went with staging
    info = json.loads((out / "scene.json").read_text())
    assert info["camera_models"] == ["PINHOLE"]
    assert info["undistortion"]["camera_models"] == ["SIMPLE_RADIAL"]
    assert info["source"]["model"] == str(colmap.model.resolve())
    scene = load_scene_folder(out)
    for new_id, view in enumerate(colmap.order):
        cam = read_cam_file(out / "cams" / f"{new_id:08d}_cam.txt")
        np.testing.assert_allclose(cam.extrinsic, colmap.cams[view].extrinsic, atol=1e-6)
        truth = read_image(synth / "images" / f"{view:08d}.png").astype(np.float32)
        k_truth = colmap.cams[view].intrinsic
        imported = read_image(scene.views[new_id].image_path)
        right = _error(imported, cam.intrinsic, k_truth, truth)
        nudged = [_error(imported, cam.intrinsic, k, truth) for k in _nudged(k_truth)]
        assert right < min(nudged), (new_id, right, nudged)
        k_naive = k_truth.copy()  # the distorted file with the pinhole part of its camera
        k_naive[1, 2] += colmap.pad_top[view]
        assert right < 0.7 * _error(read_image(colmap.images / colmap.names[view]), k_naive, k_truth, truth)
        uvd = np.load(out / "sfm" / f"{new_id:08d}.npy")
        pix = k_truth @ np.linalg.inv(cam.intrinsic) @ np.stack([uvd[:, 0], uvd[:, 1], np.ones(len(uvd))])
        rows, cols = np.rint(pix[1] / pix[2]).astype(int), np.rint(pix[0] / pix[2]).astype(int)
        keep = (rows >= 0) & (rows < truth.shape[0]) & (cols >= 0) & (cols < truth.shape[1])
        gt = colmap.depths[view][rows[keep], cols[keep]]
        assert np.median(np.abs(gt - uvd[keep, 2]) / uvd[keep, 2]) < 0.01


def test_existing_out_needs_overwrite(synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=False)
    out = tmp_path / "scene"
    assert _import(colmap, out, "--max-size", "48") == 0
    capsys.readouterr()
    assert _import(colmap, out) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert load_scene_folder(out).image_size == (32, 48)
    assert _import(colmap, out, "--overwrite") == 0
    assert load_scene_folder(out).image_size == CROP


def _write_run(run: Path, scene: Path, colmap: ColmapScene, size: tuple[int, int], factor: float) -> None:
    """A run folder of the imported ``scene`` at ``size`` whose depth is the GT depth times ``factor``."""
    imported = load_scene_folder(scene)
    ids = list(imported.views)
    for new_id, view in enumerate(colmap.order):
        depth = resize_nearest(_cropped_depth(colmap, view), *size) * factor
        cam = imported.views[new_id].cam
        k = scale_intrinsics_for_resize(cam.intrinsic, size[1] / CROP[1], size[0] / CROP[0])
        write_pfm(run / "depth" / f"{new_id:08d}.pfm", depth.astype(np.float32))
        write_pfm(run / "confidence" / f"{new_id:08d}.pfm", np.ones(size, np.float32))
        write_cam_file(run / "cams" / f"{new_id:08d}_cam.txt",
                       CamFile(cam.extrinsic, k, cam.depth_min, cam.depth_interval, cam.depth_num, cam.depth_max))
        write_image(run / "images" / f"{new_id:08d}.png", np.zeros((*size, 3), np.uint8))
    write_pair_file(run / "pair.txt", imported.pairs)
    info = RunInfo(model="ramvsnet", weights="none", weights_sha256="", model_config={}, theta=1.0, num_views=3,
                   scene=str(scene), input_size=CROP, size=size, view_ids=ids)
    (run / "run.json").write_text(info.to_json())


@pytest.mark.parametrize(("size", "factor"), [(CROP, 1.0), ((32, 48), 1.0), ((32, 48), 1.05)])
def test_eval_scores_depth_at_sfm_points(synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         size: tuple[int, int], factor: float) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=False)
    scene = tmp_path / "scene"
    assert _import(colmap, scene) == 0
    run = tmp_path / "run"
    _write_run(run, scene, colmap, size, factor)  # (32, 48): as `infer --max-size 48` would
    capsys.readouterr()
    assert main(["eval", str(run)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["depth"] == {}  # no GT depth in an imported scene
    sfm = out["sfm"]
    assert sfm["views"] == CONFIG.views and sfm["coverage"] > 0.95
    if factor != 1.0:
        assert abs(sfm["median_rel"] - (factor - 1.0)) < 3e-3 and sfm["within_1pct"] < 0.1
    else:  # a GT pixel of the view it was drawn from, off-centre in the others: nearest-pixel error only
        assert sfm["median_rel"] < (0.004 if size == CROP else 0.01)
        assert sfm["within_1pct"] > (0.85 if size == CROP else 0.6)


def test_scene_to_run_pixels_follows_the_half_pixel_resize() -> None:
    k = np.array([[50.0, 0.0, 30.2], [0.0, 52.0, 20.7], [0.0, 0.0, 1.0]])
    k_run = scale_intrinsics_for_resize(k, 0.5, 0.25)
    uvd = np.array([[0.0, 0.0, 3.0], [10.5, 7.25, 9.0], [59.0, 39.0, 1.0]])
    np.testing.assert_allclose(scene_to_run_pixels(uvd, k, k_run),
                               np.stack([0.5 * (uvd[:, 0] + 0.5) - 0.5, 0.25 * (uvd[:, 1] + 0.5) - 0.5], axis=1))
    depth = np.arange(12.0).reshape(3, 4)
    np.testing.assert_array_equal(sample_nearest(depth, np.array([[0.4, 0.4], [2.6, 1.5], [3.6, 0.0], [-0.6, 1]])),
                                  [0.0, 11.0, np.nan, np.nan])


@pytest.mark.filterwarnings("ignore:.*are not in the run")  # fusion's note on the two-view run
def test_infer_and_eval_on_an_imported_scene(synth: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    colmap = write_colmap_model(synth, tmp_path / "colmap", text=True)
    scene = tmp_path / "scene"
    assert _import(colmap, scene, "--max-size", "64") == 0
    run = tmp_path / "run"
    assert main(["infer", str(scene), "--out", str(run), "--views", "3", "--only", "0", "3", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(run)]) == 0
    sfm = json.loads(capsys.readouterr().out)["sfm"]
    assert sfm["views"] == 2 and sfm["coverage"] > 0.95
    assert sfm["abs_rel"] < 0.1 and sfm["within_1pct"] > 0.2


def test_depth_inferred_on_the_import_matches_the_original(synth: Path, tmp_path: Path) -> None:
    """With the original's depth lines and pair.txt put back, inference on the imported scene sees the same images
    and cameras, so its depth equals the original's (fp32: to float noise). With the import's own SfM depth ranges
    (other planes) it still agrees to well under 1 % at the median."""
    from ramvsnet.importers.colmap_export import export_colmap
    from ramvsnet.io.pfm import read_pfm

    colmap = export_colmap(synth, tmp_path / "colmap", points_per_view=300)
    imported = tmp_path / "imported"
    assert _import(colmap, imported) == 0
    runs = {}
    for name, scene in (("original", synth), ("imported", imported)):
        runs[name] = tmp_path / f"run_{name}"
        assert main(["infer", str(scene), "--out", str(runs[name]), "--views", "3", "--only", "0", "1",
                     "--precision", "fp32", "--planes", "16,8,4", "--quiet"]) == 0
    restored = tmp_path / "restored"
    import shutil

    shutil.copytree(imported, restored)
    for view in range(CONFIG.views):
        original = read_cam_file(synth / "cams" / f"{view:08d}_cam.txt")
        ours = read_cam_file(restored / "cams" / f"{view:08d}_cam.txt")
        write_cam_file(restored / "cams" / f"{view:08d}_cam.txt",
                       CamFile(ours.extrinsic, ours.intrinsic, original.depth_min, original.depth_interval,
                               original.depth_num, original.depth_max))
    shutil.copy(synth / "pair.txt", restored / "pair.txt")
    runs["restored"] = tmp_path / "run_restored"
    assert main(["infer", str(restored), "--out", str(runs["restored"]), "--views", "3", "--only", "0", "1",
                 "--precision", "fp32", "--planes", "16,8,4", "--quiet"]) == 0
    for view in (0, 1):
        base = read_pfm(runs["original"] / "depth" / f"{view:08d}.pfm")
        same = read_pfm(runs["restored"] / "depth" / f"{view:08d}.pfm")
        np.testing.assert_allclose(same, base, rtol=1e-4, atol=1e-3 * float(np.median(base)))
        own = read_pfm(runs["imported"] / "depth" / f"{view:08d}.pfm")
        assert float(np.median(np.abs(own - base) / base)) < 0.01
