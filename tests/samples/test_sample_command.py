"""``ramvsnet sample`` and ``ramvsnet synth`` from the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from ramvsnet.cli import main


def test_sample_motorcycle_and_refusal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "moto"
    assert main(["sample", "motorcycle", str(out)]) == 0
    assert (out / "pair.txt").is_file()
    assert main(["sample", "motorcycle", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already holds a scene" in err[0]


def test_synth_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "synth"
    args = ["synth", str(out), "--scenes", "1", "--views", "2", "--height", "16", "--width", "16",
            "--lightings", "1", "--no-progress"]
    assert main(args) == 0
    assert (out / "scene_0000" / "pair.txt").is_file()
    capsys.readouterr()
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0
    assert main(["synth", str(tmp_path / "x"), "--height", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--height" in err[0]
    assert not (tmp_path / "x").exists()


def test_unknown_sample_name_exits_2(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["sample", "nope", str(tmp_path / "x")])
    assert exit_info.value.code == 2
