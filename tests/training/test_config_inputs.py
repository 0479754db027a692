"""Bad training input is refused in one line (exit 2) before anything is written, and a run that fails before its
first checkpoint leaves the run folder as it was, so the same command can be run again."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.io.pfm import read_pfm, write_pfm
from ramvsnet.supervision.losses import LossConfig
from ramvsnet.training.loop import TrainRequest, train
from ramvsnet.training.presets import build_model_config, get_preset
from tests.outputs import one_error_line


def _train_argv(scene: Path, out: Path, *extra: str) -> list[str]:
    return ["train", "--preset", "tiny", "--data", str(scene), "--out", str(out), "--max-steps", "2", "--quiet",
            *extra]


def _blank_depths(scene: Path, value: float) -> None:
    for path in sorted((scene / "depths").glob("*.pfm")):
        write_pfm(path, np.full_like(read_pfm(path), value))


@pytest.mark.parametrize(("overrides", "key", "text"), [
    (["loss.stage_weights=[1,1]"], "loss.stage_weights", "3 stages"),
    (["loss.stage_weights=[0,0,0]"], "loss.stage_weights", "at least one weight > 0"),
    (["loss.stage_weights=[1,-1,1]"], "loss.stage_weights", "≥ 0"),
    (["loss.patch_size=4", "distance_start_epoch=0"], "loss.patch_size", "positive odd integer"),
    (["loss.patch_size=0", "distance_start_epoch=0"], "loss.patch_size", "positive odd integer"),
    (["loss.patch_size=-3", "distance_start_epoch=0"], "loss.patch_size", "positive odd integer"),
    (["loss.distance_weight=-0.1"], "loss.distance_weight", "≥ 0"),
    (["crop_height=100000"], "crop_height", "larger than the training images"),
    (["crop_height=4096", "crop_width=4096"], "crop_height", "larger than the training images"),
    (["crop_width=96"], "crop_width", "choose crop_width ≤ 64"),
])
def test_bad_set_values_exit_2_before_anything_is_written(tiny_scene, tmp_path, capsys, overrides, key, text):
    out = tmp_path / "run"
    argv = _train_argv(tiny_scene, out, *[arg for o in overrides for arg in ("--set", o)])
    assert main(argv) == 2
    err = one_error_line(capsys)
    assert f"--set: {key}: " in err and text in err
    assert not out.exists()


def test_stage_weights_are_checked_against_the_model_through_the_api(tiny_scene, tmp_path):
    preset = get_preset("tiny")
    config = dataclasses.replace(preset.train, loss=LossConfig(stage_weights=(1.0, 1.0)))
    request = TrainRequest(config=config, model_config=build_model_config("ramvsnet", preset), data=[tiny_scene],
                           out=tmp_path / "run", progress=False, max_steps=1)
    with pytest.raises(InputError, match="loss.stage_weights.*3 stages"):
        train(request)
    assert not (tmp_path / "run").exists()


def test_loss_config_refuses_an_even_patch_size():
    with pytest.raises(InputError, match="patch_size"):
        LossConfig(patch_size=4)


@pytest.mark.parametrize("value", [0.0, float("nan")])
def test_gt_depth_without_a_valid_pixel_is_refused(tiny_scene, tmp_path, capsys, value):
    _blank_depths(tiny_scene, value)
    out = tmp_path / "run"
    assert main(_train_argv(tiny_scene, out)) == 2
    err = one_error_line(capsys)
    assert ".pfm: depth: has no valid GT pixel" in err and str(tiny_scene / "depths") in err
    assert not out.exists()


def test_gt_depth_check_reaches_the_cli_from_a_worker_process(tiny_scene, tmp_path, capsys):
    _blank_depths(tiny_scene, 0.0)
    assert main(_train_argv(tiny_scene, tmp_path / "run", "--set", "num_workers=1")) == 2
    assert ".pfm: depth: has no valid GT pixel" in one_error_line(capsys)


def test_one_empty_depth_map_among_good_ones_is_named(tiny_scene, tmp_path, capsys):
    bad = tiny_scene / "depths" / "00000001.pfm"
    write_pfm(bad, np.zeros_like(read_pfm(bad)))
    assert main(_train_argv(tiny_scene, tmp_path / "run", "--max-steps", "6")) == 2  # the last wins
    assert str(bad) in one_error_line(capsys)


def test_rerun_needs_an_rrd_file(tiny_scene, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_train_argv(tiny_scene, out, "--rerun", str(tmp_path / "x.txt"))) == 2
    err = one_error_line(capsys)
    assert "x.txt: the recording must end in .rrd" in err
    assert not out.exists() and not (tmp_path / "x.txt").exists()


def test_failure_before_the_first_checkpoint_does_not_block_a_rerun(tiny_scene, tmp_path, monkeypatch):
    """A crash in the first step (out of memory, say) leaves no config.json that would make the rerun refused."""
    import ramvsnet.training.loop as loop

    out = tmp_path / "run"

    def out_of_memory(*args, **kwargs):
        raise MemoryError("simulated")

    with monkeypatch.context() as patch:
        patch.setattr(loop, "optimisation_step", out_of_memory)
        with pytest.raises(MemoryError):
            main(_train_argv(tiny_scene, out))
    assert not out.exists() or not any(out.iterdir())
    assert main(_train_argv(tiny_scene, out)) == 0
    assert {p.name for p in out.iterdir()} == {"checkpoint.safetensors", "config.json", "log.jsonl"}


def test_failed_overwrite_keeps_the_earlier_run(tiny_scene, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_train_argv(tiny_scene, out, "--max-steps", "1", "--export-on-stop")) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    _blank_depths(tiny_scene, 0.0)
    capsys.readouterr()
    assert main(_train_argv(tiny_scene, out, "--overwrite")) == 2
    assert "no valid GT pixel" in one_error_line(capsys)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
