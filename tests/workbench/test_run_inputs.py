"""Bad run folders and options given to ``ramvsnet record`` and ``ramvsnet view``: one line, exit 2, nothing left."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.io.pfm import write_pfm
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import save_weights
from tests.scene_factory import write_plane_scene
from workbench.recording import RecordConfig, record_run

HEIGHT, WIDTH = 64, 80


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 3-view 64×80 run (tiny untrained RA-MVSNet, --save-volumes) of a plane scene."""
    root = tmp_path_factory.mktemp("run_inputs")
    torch.manual_seed(0)
    weights = save_weights(CascadeMVSNet(ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4))), root / "w.safetensors", {})
    scene = write_plane_scene(root / "scene", num_views=3, height=HEIGHT, width=WIDTH)
    assert main(["infer", str(scene), "--out", str(root / "run"), "--weights", str(weights), "--views", "3",
                 "--save-volumes", "--quiet"]) == 0
    return root / "run"


def _copy(run: Path, to: Path) -> Path:
    shutil.copytree(run, to)
    return to


def _edit_run_json(run: Path, **changes: object) -> None:
    info = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**info, **changes}))


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def _no_server(monkeypatch: pytest.MonkeyPatch) -> None:
    """A `view` that gets as far as serving stops at once (Ctrl-C in its wait loop) instead of serving forever."""
    from ramvsnet.cli import view_command

    def interrupt(seconds: float) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(view_command.time, "sleep", interrupt)


@pytest.mark.parametrize("folder", ["depth", "confidence"])
def test_record_refuses_a_map_of_another_size(small_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              folder: str) -> None:
    run = _copy(small_run, tmp_path / "run")
    write_pfm(run / folder / "00000000.pfm", np.full((32, 40), 600.0, np.float32))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert main(["record", str(run), "--out", str(out_dir / "r.rrd")]) == 2
    err = _one_line(capsys)
    assert f"{folder}/00000000.pfm: size: is 32×40, run.json says {HEIGHT}×{WIDTH}" in err
    assert list(out_dir.iterdir()) == []  # no recording, no temporary file


def test_record_refuses_a_colour_depth_map(small_run: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    run = _copy(small_run, tmp_path / "run")
    write_pfm(run / "depth" / "00000001.pfm", np.full((HEIGHT, WIDTH, 3), 600.0, np.float32))
    assert main(["record", str(run), "--out", str(tmp_path / "r.rrd")]) == 2
    err = _one_line(capsys)
    assert "00000001.pfm: channels: has 3 channels" in err
    assert not (tmp_path / "r.rrd").exists()


@pytest.mark.parametrize("folder", ["depth", "confidence"])
def test_view_refuses_a_map_of_another_size(small_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            monkeypatch: pytest.MonkeyPatch, folder: str) -> None:
    _no_server(monkeypatch)
    run = _copy(small_run, tmp_path / "run")
    write_pfm(run / folder / "00000002.pfm", np.full((32, 40), 0.5, np.float32))
    assert main(["view", str(run), "--port", "0"]) == 2
    assert f"{folder}/00000002.pfm: size: is 32×40, run.json says {HEIGHT}×{WIDTH}" in _one_line(capsys)


def test_record_refuses_a_view_given_twice(small_run: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["record", str(small_run), "--out", str(tmp_path / "r.rrd"), "--only", "0", "0"]) == 2
    assert _one_line(capsys).endswith("--only: view 0 given more than once")
    assert not (tmp_path / "r.rrd").exists()

    with pytest.raises(InputError, match="more than once"):  # the library refuses them too
        record_run(small_run, tmp_path / "r.rrd", RecordConfig(views=(1, 0, 1)))


def test_record_on_a_full_disk_is_one_line_and_leaves_nothing(small_run: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str],
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """Rerun's file writer stops on a full disk (ENOSPC) and flush raises; simulated here."""
    import rerun as rr

    def failing_flush(self: rr.RecordingStream, *args: object, **kwargs: object) -> None:
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(rr.RecordingStream, "flush", failing_flush)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "x.rrd"
    assert main(["record", str(small_run), "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert f"{out}: writing the recording failed (disk full?" in err
    assert list(out_dir.iterdir()) == []  # no partial .rrd, no temporary file


@pytest.mark.parametrize("change", ["scene", "size", "views"])
def test_view_compare_refuses_a_run_of_another_scene(small_run: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch, change: str) -> None:
    _no_server(monkeypatch)
    other = _copy(small_run, tmp_path / "other")
    info = json.loads((other / "run.json").read_text())
    changes = {"scene": {"scene": str(tmp_path / "another_scene")}, "size": {"size": [48, 64]},
               "views": {"view_ids": info["view_ids"][:2]}}[change]
    _edit_run_json(other, **changes)
    assert main(["view", str(small_run), "--compare", str(other), "--port", "0"]) == 2
    err = _one_line(capsys)
    assert "--compare: " in err and "not a run of the same scene" in err
    expected = {"scene": "another_scene", "size": "size 48×64, not 64×80", "views": "2 views (0, 1), not 3 views"}
    assert expected[change] in err


def test_view_compare_accepts_another_run_of_the_same_scene(small_run: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str],
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Another model's run of the same scene (the A/B use) serves; so does a run whose scene path is spelled
    differently but names the same folder."""
    _no_server(monkeypatch)
    other = _copy(small_run, tmp_path / "other")
    scene = json.loads((small_run / "run.json").read_text())["scene"]
    _edit_run_json(other, model="casmvsnet", theta=1.0, scene=scene + "/./")
    assert main(["view", str(small_run), "--compare", str(other), "--port", "0"]) == 0
    assert "serving" in capsys.readouterr().out
