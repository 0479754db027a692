from __future__ import annotations

import shutil

from ramvsnet.cli import main


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


def test_unknown_set_key_exits_2(tiny_scene, tmp_path, capsys):
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "run"),
                 "--set", "no_such_key=3", "--no-progress"])
    assert code == 2
    assert "no_such_key" in _one_error_line(capsys)


def test_resume_without_checkpoint_exits_2(tiny_scene, tmp_path, capsys):
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "run"),
                 "--resume", "--no-progress"])
    assert code == 2
    assert "checkpoint.safetensors" in _one_error_line(capsys)


def test_corrupt_checkpoint_exits_2(tiny_scene, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.safetensors").write_bytes(b"garbage")
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(run), "--resume",
                 "--no-progress"])
    assert code == 2
    assert "not a readable checkpoint" in _one_error_line(capsys)


def test_scene_without_depths_exits_2(tiny_scene, tmp_path, capsys):
    shutil.rmtree(tiny_scene / "depths")
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(tmp_path / "run"),
                 "--no-progress"])
    assert code == 2
    assert "depth" in _one_error_line(capsys)


def test_cli_trains_and_stops_at_max_steps(tiny_scene, tmp_path, capsys):
    run = tmp_path / "run"
    code = main(["train", "--preset", "tiny", "--data", str(tiny_scene), "--out", str(run), "--max-steps", "1",
                 "--set", "model.num_hypotheses=[8, 4, 2]", "--no-progress", "--export-on-stop"])
    assert code == 0
    assert (run / "checkpoint.safetensors").is_file() and (run / "model.safetensors").is_file()
    assert "stopped at step 1" in capsys.readouterr().out
