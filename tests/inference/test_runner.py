"""Inference writes a self-contained run folder whose depth obeys the θ-fusion rule of docs/THETA.md."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.io.pfm import read_pfm
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.fusion import theta_fusion
from ramvsnet.models.weights import save_weights
from tests.scene_factory import write_plane_scene
from tests.spy import count_calls

TINY = dict(num_hypotheses=(8, 4, 4))


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("weights")
    torch.manual_seed(0)
    paths = {}
    for name, config in (("ramvsnet", ModelConfig.ramvsnet(**TINY)), ("casmvsnet", ModelConfig.casmvsnet(**TINY))):
        paths[name] = save_weights(CascadeMVSNet(config), root / f"{name}.safetensors", {"note": "untrained"})
    return paths


@pytest.fixture(scope="module")
def odd_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3-view scene of 70×90 pixels: neither side is a multiple of 32."""
    return write_plane_scene(tmp_path_factory.mktemp("scene") / "plane", num_views=3, height=70, width=90)


def _infer(scene: Path, out: Path, weights: Path, *extra: str) -> int:
    return main(["infer", str(scene), "--out", str(out), "--weights", str(weights), "--views", "3", "--quiet",
                 *extra])


def test_run_folder_layout_and_depth_contract(odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _infer(odd_scene, out, tiny_weights["ramvsnet"], "--save-volumes", "--theta", "0.3") == 0
    run = RunFolder.open(out)
    info = run.info()
    assert info.theta == pytest.approx(0.3)
    assert info.size == (70, 90) and info.input_size == (70, 90)
    assert len(info.weights_sha256) == 64
    assert sorted(info.view_ids) == [0, 1, 2]
    for view in info.view_ids:
        depth = run.read_depth(view)
        confidence = run.read_confidence(view)
        assert depth.shape == confidence.shape == (70, 90)
        assert np.all((confidence >= 0) & (confidence <= 1 + 1e-6))
        stages = run.read_volumes(view)
        assert [s.prob.shape for s in stages] == [(8, 18, 23), (4, 35, 45), (4, 70, 90)]
        for stage in stages:
            np.testing.assert_allclose(stage.prob.sum(axis=0), 1.0, atol=5e-3)  # float16 storage
            assert stage.sdf is not None and np.all(np.abs(stage.sdf) <= 1)
        last = stages[-1]
        fused = theta_fusion(*(torch.from_numpy(a)[None] for a in (last.prob, last.sdf, last.hypotheses)),
                             info.theta)[0].numpy()
        # The stored probabilities are float16 (relative error ~5e-4); the depth itself is float32.
        np.testing.assert_allclose(fused, depth, rtol=2e-4)
        assert run.read_cam(view).intrinsic.shape == (3, 3)
        assert run.image_path(view).is_file()
    assert run.pair_path.is_file()


def test_fusion_stages_option_reaches_the_model(odd_scene: Path, tiny_weights: dict[str, Path],
                                                tmp_path: Path) -> None:
    """--fusion-stages last: stage 1 and 2 keep the expectation (run.json records the choice)."""
    out = tmp_path / "run"
    assert _infer(odd_scene, out, tiny_weights["ramvsnet"], "--fusion-stages", "last", "--only", "0") == 0
    assert RunFolder.open(out).info().model_config["fusion_stages"] == "last"
    with pytest.raises(SystemExit) as exit_info:  # argparse: usage and the error, exit 2
        _infer(odd_scene, tmp_path / "bad", tiny_weights["ramvsnet"], "--fusion-stages", "first")
    assert exit_info.value.code == 2 and not (tmp_path / "bad").exists()


def test_casmvsnet_volumes_have_no_distance(odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _infer(odd_scene, out, tiny_weights["casmvsnet"], "--save-volumes", "--only", "1") == 0
    run = RunFolder.open(out)
    assert run.info().model == "casmvsnet" and run.info().view_ids == [1]
    with np.load(run.volumes_path(1)) as data:
        assert "sdf_stage3" not in data and "prob_stage3" in data


def test_max_size_rescales_depth_and_camera(odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert _infer(odd_scene, out, tiny_weights["ramvsnet"], "--max-size", "45") == 0
    run = RunFolder.open(out)
    assert read_pfm(run.depth_path(0)).shape == (35, 45)
    original = json.loads((out / "run.json").read_text())
    assert original["input_size"] == [70, 90] and original["size"] == [35, 45]
    # The half-pixel convention: cx' = s (cx + 0.5) - 0.5 with s = 0.5.
    from ramvsnet.io.cam_file import read_cam_file

    k_full = read_cam_file(odd_scene / "cams" / "00000000_cam.txt").intrinsic
    k_half = run.read_cam(0).intrinsic
    assert k_half[0, 2] == pytest.approx(0.5 * (k_full[0, 2] + 0.5) - 0.5)
    assert k_half[0, 0] == pytest.approx(0.5 * k_full[0, 0])


def test_existing_output_is_refused(odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    out.mkdir()
    assert _infer(odd_scene, out, tiny_weights["ramvsnet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already exists" in err[0] and str(out) in err[0]


def test_bad_options_exit_2_with_one_line(odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    for extra in (["--views", "1"], ["--theta", "1.5"]):
        assert _infer(odd_scene, tmp_path / "run", tiny_weights["ramvsnet"], *extra) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert _infer(odd_scene, tmp_path / "run", tmp_path / "missing.safetensors") == 2
    err = capsys.readouterr().err
    assert "missing.safetensors" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()  # nothing half-written


def test_corrupt_volumes_file_is_one_line_error(tmp_path: Path) -> None:
    from ramvsnet.errors import InputError
    from ramvsnet.inference.run_folder import read_volumes

    path = tmp_path / "00000000.npz"
    path.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(InputError, match="cannot read volumes"):
        read_volumes(path)


def test_run_json_scene_is_absolute_folder_mode_follows_umask_and_no_lock_is_left(
        odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import json
    import os

    monkeypatch.chdir(odd_scene.parent)
    old = os.umask(0o022)
    try:
        assert _infer(Path(odd_scene.name), tmp_path / "run", tiny_weights["ramvsnet"], "--only", "0") == 0
    finally:
        os.umask(old)
    scene = json.loads((tmp_path / "run" / "run.json").read_text())["scene"]
    assert Path(scene).is_absolute() and Path(scene) == odd_scene.resolve()
    assert (tmp_path / "run").stat().st_mode & 0o777 == 0o755
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no run.lock, no .tmp- folder


def test_infer_stage_memory_gives_the_same_depths_in_row_tiles(tmp_path, capsys, monkeypatch):
    from ramvsnet.models import cascade

    plane_scene = write_plane_scene(tmp_path / "tall", num_views=3, height=256, width=48)
    tilings = count_calls(monkeypatch, cascade.CascadeMVSNet, "_row_tiles")
    whole, tiled = tmp_path / "whole", tmp_path / "tiled"
    common = ["--model", "casmvsnet", "--views", "2", "--planes", "16,8,4", "--quiet"]
    assert main(["infer", str(plane_scene), "--out", str(whole), *common]) == 0
    assert main(["infer", str(plane_scene), "--out", str(tiled), "--stage-memory-mb", "0.01", *common]) == 0
    assert max(len(tiles) for tiles in tilings) == 4  # stage 3's 256 rows in bands of 64
    assert RunFolder(tiled).info().stage_memory_mb == 0.01 and RunFolder(whole).info().stage_memory_mb is None
    for path in sorted((whole / "depth").iterdir()):
        a, b = read_pfm(path), read_pfm(tiled / "depth" / path.name)
        np.testing.assert_allclose(b, a, rtol=1e-4, atol=1e-3)
    capsys.readouterr()
    assert main(["infer", str(plane_scene), "--out", str(tmp_path / "bad"), "--stage-memory-mb", "-1",
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--stage-memory-mb" in err[0]
    assert not (tmp_path / "bad").exists()


def test_infer_computes_each_views_features_once_and_the_same_depths(tiny_weights, tmp_path, monkeypatch):
    from ramvsnet.inference import runner

    scene = write_plane_scene(tmp_path / "scene", num_views=5, height=64, width=64)
    common = ["--weights", str(tiny_weights["ramvsnet"]), "--views", "3", "--quiet"]
    extractions = count_calls(monkeypatch, CascadeMVSNet, "view_features")
    assert main(["infer", str(scene), "--out", str(tmp_path / "cached"), *common]) == 0
    assert len(extractions) == 5  # each of the 5 views once, not 3 per reference
    dropped: list[int] = []
    real_drop = runner._ViewCache.drop
    monkeypatch.setattr(runner._ViewCache, "drop", lambda self, v: (dropped.append(v), real_drop(self, v))[1])
    loads = count_calls(monkeypatch, runner, "resize_view")
    assert main(["infer", str(scene), "--out", str(tmp_path / "again"), *common]) == 0
    assert sorted(dropped) == [0, 1, 2, 3, 4] and len(loads) == 5  # each image loaded once, dropped after its last use
    assert main(["infer", str(scene), "--out", str(tmp_path / "budget"), "--stage-memory-mb", "1000", *common]) == 0
    assert len(extractions) == 2 * 5 + 5 * 3  # a run under a memory budget keeps no features between forwards
    monkeypatch.setattr(runner._FeatureCache, "get", lambda self, ids, step, plan, device: None)
    assert main(["infer", str(scene), "--out", str(tmp_path / "plain"), *common]) == 0
    assert len(extractions) == 2 * 5 + 2 * 5 * 3  # without the cache every forward computes its own
    for path in sorted((tmp_path / "plain" / "depth").iterdir()):
        for other in ("cached", "budget"):
            np.testing.assert_array_equal(read_pfm(tmp_path / other / "depth" / path.name), read_pfm(path))


def test_a_failed_write_stops_infer_and_leaves_no_run(odd_scene: Path, tiny_weights: dict[str, Path],
                                                       tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """Writes run beside the next forward; a write that fails (here the second view's image, disk full) still
    stops the command, as one line naming the run and exit 2, and nothing is left under the output name or
    beside it."""
    from ramvsnet.inference import runner

    calls = []
    real = runner.write_image

    def failing(path, image):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(path, image)

    monkeypatch.setattr(runner, "write_image", failing)
    assert _infer(odd_scene, tmp_path / "run", tiny_weights["ramvsnet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and str(tmp_path / "run") in err[0]
    assert len(calls) == 2
    assert list(tmp_path.iterdir()) == []


def test_saved_volumes_are_the_forwards_float16_values(odd_scene: Path, tiny_weights: dict[str, Path],
                                                        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The volumes are cast with torch before writing: the same float16 bits as numpy's cast of the float32."""
    from ramvsnet.inference import runner

    seen = {}
    real = runner.stage_volumes

    def keep(output, size, dtype=torch.float32, step=1):
        seen["float32"] = real(output, size, step=step)
        return real(output, size, dtype, step=step)

    monkeypatch.setattr(runner, "stage_volumes", keep)
    assert _infer(odd_scene, tmp_path / "run", tiny_weights["ramvsnet"], "--save-volumes", "--only", "0") == 0
    stored = RunFolder.open(tmp_path / "run").read_volumes(0)
    with np.load(RunFolder.open(tmp_path / "run").volumes_path(0)) as members:
        assert members["prob_stage1"].dtype == np.float16 and members["hypo_stage1"].dtype == np.float32
    for want, got in zip(seen["float32"], stored):  # read back as float32, exactly the stored float16 values
        np.testing.assert_array_equal(got.prob, want.prob.astype(np.float16).astype(np.float32))
        np.testing.assert_array_equal(got.sdf, want.sdf.astype(np.float16).astype(np.float32))
        np.testing.assert_array_equal(got.hypotheses, want.hypotheses)


def test_upscale_runs_the_network_on_enlarged_images_and_keeps_the_runs_grids(
        odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--upscale 2: the forward sees 140×180 images, the run folder keeps 70×90 maps and the stage grids of a
    plain run, each the forward's every second pixel; the stored volumes re-fuse to the stored depth."""
    from ramvsnet.inference import runner

    finals = []
    real = runner.final_maps

    def capture(output, size, upscale=1):
        finals.append(output.final.depth[0].float().clone())
        return real(output, size, upscale)

    monkeypatch.setattr(runner, "final_maps", capture)
    out = tmp_path / "run"
    assert _infer(odd_scene, out, tiny_weights["ramvsnet"], "--save-volumes", "--upscale", "2") == 0
    run = RunFolder.open(out)
    info = run.info()
    assert info.size == (70, 90) and info.upscale == 2 and info.upscale_at == "all"
    assert len(finals) == len(info.view_ids)  # one forward per view
    for view, final in zip(_forward_order(info), finals):
        depth = run.read_depth(view)
        assert final.shape == (160, 192)  # 140×180 padded to the network's multiple of 32
        np.testing.assert_array_equal(depth, final[:140:2, :180:2].numpy())
        stages = run.read_volumes(view)
        assert [s.prob.shape for s in stages] == [(8, 18, 23), (4, 35, 45), (4, 70, 90)]
        last = stages[-1]
        fused = theta_fusion(*(torch.from_numpy(a)[None] for a in (last.prob, last.sdf, last.hypotheses)),
                             info.theta)[0].numpy()
        np.testing.assert_allclose(fused, depth, rtol=2e-4)
        assert run.read_cam(view).intrinsic == pytest.approx(
            scene_intrinsic(odd_scene, view))  # the run's own camera, not the enlarged one
        assert read_pfm(run.confidence_path(view)).shape == (70, 90)


def _forward_order(info) -> list[int]:
    """The reference views in the order ``infer`` ran them (``feature_reuse.reference_order``)."""
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.inference.feature_reuse import reference_order

    scene = load_scene_folder(info.scene)
    sets = {v: [v, *[s for s, _ in scene.pairs[v]][: info.num_views - 1]] for v in info.view_ids}
    return reference_order(sets, info.view_ids)


def test_upscale_at_edges_takes_the_enlarged_maps_only_at_the_plain_depth_edges(
        odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--upscale 2 --upscale-at edges: per view a plain forward (70×90 network) and an enlarged one (140×180);
    the written maps are the enlarged forward's on the plain depth map's edge mask and the plain one's elsewhere,
    and they equal those of two separate runs (--upscale 1 and --upscale 2) merged the same way. So do the
    volumes of stages 2 and 3 on their grids; stage 1 is the plain run's; the last stage re-fuses to the depth.
    Each image is read and resized once, and enlarged once, for both forwards."""
    from ramvsnet.inference import edge_merge, runner

    def mask_of(plain: np.ndarray) -> np.ndarray:
        """An untrained network's depth of a plane has no 2 % steps: the edge test at its 90th percentile."""
        spread = (cv2.dilate(plain, np.ones((3, 3))) - cv2.erode(plain, np.ones((3, 3)))) / plain
        return edge_merge.depth_edges(plain, step=float(np.quantile(spread, 0.9)), dilation=1)

    shapes = []
    real = runner.final_maps

    def capture(output, size, upscale=1):
        shapes.append((tuple(output.final.depth.shape[1:]), upscale))
        return real(output, size, upscale)

    monkeypatch.setattr(runner, "final_maps", capture)
    monkeypatch.setattr(runner, "depth_edges", mask_of)
    loads = count_calls(monkeypatch, runner, "resize_view")
    enlargements = count_calls(monkeypatch, runner, "enlarge_view")
    out = tmp_path / "edges"
    assert _infer(odd_scene, out, tiny_weights["ramvsnet"], "--upscale", "2", "--upscale-at", "edges",
                  "--save-volumes") == 0
    monkeypatch.setattr(runner, "final_maps", real)
    info = RunFolder.open(out).info()
    assert info.upscale == 2 and info.upscale_at == "edges" and info.save_volumes
    num_views = len(load_scene_folder(odd_scene).view_ids)
    assert len(loads) == num_views and len(enlargements) == num_views  # one read and one enlargement a view
    assert shapes == [((96, 96), 1), ((160, 192), 2)] * len(info.view_ids)  # plain first, then enlarged
    assert _infer(odd_scene, tmp_path / "x1", tiny_weights["ramvsnet"], "--save-volumes") == 0
    assert _infer(odd_scene, tmp_path / "x2", tiny_weights["ramvsnet"], "--upscale", "2", "--save-volumes") == 0
    runs = {name: RunFolder.open(tmp_path / name) for name in ("edges", "x1", "x2")}
    edge_pixels = 0
    for view in info.view_ids:
        plain, enlarged, merged = (runs[n].read_depth(view) for n in ("x1", "x2", "edges"))
        mask = mask_of(plain)
        edge_pixels += int(mask.sum())
        np.testing.assert_array_equal(merged, np.where(mask, enlarged, plain))
        confidences = [read_pfm(runs[n].confidence_path(view)) for n in ("x1", "x2", "edges")]
        np.testing.assert_array_equal(confidences[2], np.where(mask, confidences[1], confidences[0]))
        kept = [read_pfm(runs[n].kept_mass_path(view)) for n in ("x1", "x2", "edges")]
        np.testing.assert_array_equal(kept[2], np.where(mask, kept[1], kept[0]))
        low, high, both = (runs[n].read_volumes(view) for n in ("x1", "x2", "edges"))
        for name in ("prob", "sdf", "hypotheses"):
            np.testing.assert_array_equal(getattr(both[0], name), getattr(low[0], name))
            for stage, stride in ((1, 2), (2, 1)):
                on_grid = mask[::stride, ::stride][None]
                np.testing.assert_array_equal(getattr(both[stage], name),
                                              np.where(on_grid, getattr(high[stage], name),
                                                       getattr(low[stage], name)))
        last = both[-1]
        fused = theta_fusion(*(torch.from_numpy(a)[None] for a in (last.prob, last.sdf, last.hypotheses)),
                             info.theta)[0].numpy()
        np.testing.assert_allclose(fused, merged, rtol=2e-4)
    assert 0 < edge_pixels < 0.9 * len(info.view_ids) * 70 * 90  # both sources appear


def test_upscale_at_edges_refuses_what_it_cannot_do(odd_scene: Path, tiny_weights: dict[str, Path],
                                                    tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _infer(odd_scene, tmp_path / "run", tiny_weights["ramvsnet"], "--upscale-at", "edges") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--upscale-at" in err[0] and "--upscale 2" in err[0]
    with pytest.raises(SystemExit) as exit_info:
        _infer(odd_scene, tmp_path / "run", tiny_weights["ramvsnet"], "--upscale", "2", "--upscale-at", "edge")
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--upscale-at" in err[0] and "invalid choice" in err[0]
    assert not (tmp_path / "run").exists()


def scene_intrinsic(scene: Path, view: int) -> np.ndarray:
    from ramvsnet.io.cam_file import read_cam_file

    return read_cam_file(scene / "cams" / f"{view:08d}_cam.txt").intrinsic


@pytest.mark.parametrize("value", ["0", "5", "-1"])
def test_bad_upscale_is_one_line_naming_the_option(odd_scene: Path, tiny_weights: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str], value: str) -> None:
    assert _infer(odd_scene, tmp_path / "run", tiny_weights["ramvsnet"], "--upscale", value) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--upscale" in err[0]
    assert not (tmp_path / "run").exists()
