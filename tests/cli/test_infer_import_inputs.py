"""``ramvsnet infer``'s guards on its inputs: ``--overwrite`` replaces only an empty or a run folder (never the
scene, a folder around it or any other folder), ``--model`` must match ``--weights``, ``--theta`` needs RA-MVSNet."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import save_weights
from tests.outputs import folder_snapshot, one_error_line
from tests.scene_factory import write_plane_scene

TINY = dict(num_hypotheses=(8, 4, 4))


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("weights")
    torch.manual_seed(0)
    return {name: save_weights(CascadeMVSNet(config), root / f"{name}.safetensors", {"note": "untrained"})
            for name, config in (("ramvsnet", ModelConfig.ramvsnet(**TINY)),
                                 ("casmvsnet", ModelConfig.casmvsnet(**TINY)))}


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_plane_scene(tmp_path_factory.mktemp("scene") / "plane", num_views=3, height=64, width=80)


def _infer(scene: Path, out: Path, weights: Path, *extra: str) -> int:
    return main(["infer", str(scene), "--out", str(out), "--weights", str(weights), "--views", "3", "--only", "0",
                 "--precision", "fp32", "--device", "cpu", "--quiet", *extra])


def test_overwrite_never_replaces_the_scene_folder(scene: Path, tiny_weights: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    copy = shutil.copytree(scene, tmp_path / "s1")
    before = folder_snapshot(copy)
    assert _infer(copy, copy, tiny_weights["ramvsnet"], "--overwrite") == 2
    line = one_error_line(capsys)
    assert str(copy) in line and "scene folder" in line and "Traceback" not in line
    assert folder_snapshot(copy) == before


def test_out_around_the_scene_is_refused_and_a_run_inside_it_is_not(scene: Path, tiny_weights: dict[str, Path],
                                                                     tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    copy = shutil.copytree(scene, tmp_path / "parent" / "s1")
    before = folder_snapshot(tmp_path / "parent")
    out = tmp_path / "parent"
    assert _infer(copy, out, tiny_weights["ramvsnet"], "--overwrite") == 2
    line = one_error_line(capsys)
    assert line.startswith(f"ramvsnet infer: error: {out}: ") and "contains the scene" in line
    assert folder_snapshot(tmp_path / "parent") == before  # no run, no lock file left in the scene
    scene_files = folder_snapshot(copy)
    for extra in ((), ("--overwrite",)):  # a run folder inside the scene, written and then replaced
        assert _infer(copy, copy / "runs" / "ra", tiny_weights["ramvsnet"], *extra) == 0
    after = {name: data for name, data in folder_snapshot(copy).items() if not name.startswith("runs")}
    assert after == scene_files and (copy / "runs" / "ra" / "run.json").is_file()


def test_overwrite_refuses_an_unrelated_folder_and_another_scene(scene: Path, tiny_weights: dict[str, Path],
                                                                 tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    notes = tmp_path / "v"
    (notes / "sub").mkdir(parents=True)
    (notes / "notes.txt").write_text("keep\n")
    other = shutil.copytree(scene, tmp_path / "other_scene")
    for folder, says in ((notes, "not a ramvsnet run folder (no run.json)"), (other, "not a ramvsnet run folder")):
        before = folder_snapshot(folder)
        for extra in ((), ("--overwrite",)):
            assert _infer(scene, folder, tiny_weights["ramvsnet"], *extra) == 2
            line = one_error_line(capsys)
            assert str(folder) in line and says in line and "pass --overwrite" not in line
        assert folder_snapshot(folder) == before


def test_overwrite_replaces_a_run_folder_and_an_empty_folder(scene: Path, tiny_weights: dict[str, Path],
                                                             tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert _infer(scene, run, tiny_weights["ramvsnet"]) == 0
    capsys.readouterr()
    assert _infer(scene, run, tiny_weights["ramvsnet"]) == 2
    assert "already exists; pass --overwrite" in one_error_line(capsys)
    (run / "points.ply").write_bytes(b"derived from the run")  # what fuse adds: replaced with the run
    assert _infer(scene, run, tiny_weights["ramvsnet"], "--overwrite") == 0
    assert RunFolder.open(run).info().view_ids == [0] and not (run / "points.ply").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _infer(scene, empty, tiny_weights["ramvsnet"], "--overwrite") == 0
    assert RunFolder.open(empty).info().model == "ramvsnet"


@pytest.mark.parametrize(("asked", "held"), [("casmvsnet", "ramvsnet"), ("ramvsnet", "casmvsnet")])
def test_a_model_that_contradicts_the_weights_is_refused(scene: Path, tiny_weights: dict[str, Path],
                                                         tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                         asked: str, held: str) -> None:
    out = tmp_path / "run"
    assert _infer(scene, out, tiny_weights[held], "--model", asked) == 2
    line = one_error_line(capsys)
    assert str(tiny_weights[held]) in line and f"holds {held} weights" in line and f"--model {asked}" in line
    assert not out.exists()


@pytest.mark.parametrize("option", [("--theta", "0.5"), ("--fusion-stages", "last"), ("--fusion-fallback", "drop"),
                                    ("--min-kept-mass", "0.01")])
def test_theta_fusion_options_are_refused_for_casmvsnet_weights(scene: Path, tiny_weights: dict[str, Path],
                                                               tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                               option: tuple[str, str]) -> None:
    out = tmp_path / "run"
    assert _infer(scene, out, tiny_weights["casmvsnet"], *option) == 2
    line = one_error_line(capsys)
    assert line.startswith(f"ramvsnet infer: error: {option[0]}: ") and "casmvsnet" in line
    assert not out.exists()
