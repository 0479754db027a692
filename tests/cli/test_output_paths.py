"""Output paths that cannot be written (``--out`` under a regular file, an existing file, in /proc or /sys) for
``train``, ``train --rerun`` and ``demo``: one line naming the path, exit 2, no traceback, and nothing written
(no run folder, no probe left behind). ``infer`` has its own table (the output lock, tests/io/test_output_lock.py).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.io.output_path import check_output_file, check_output_folder


def _file(tmp: Path) -> Path:
    path = tmp / "notes.txt"
    path.write_text("a file, not a folder\n")
    return path


# name: (the bad path, built in the test's tmp folder; text the error line must contain)
BAD_FOLDERS: dict[str, tuple[Callable[[Path], Path], str]] = {
    "under a file": (lambda t: _file(t) / "run", "notes.txt is a file, not a folder"),
    "two levels under a file": (lambda t: _file(t) / "a" / "run", "notes.txt is a file, not a folder"),
    "an existing file": (lambda t: _file(t), "exists and is not a folder"),
    "in /proc": (lambda t: Path("/proc/ramvsnet-run"), "cannot be written"),
    "in /sys": (lambda t: Path("/sys/ramvsnet-run"), "cannot be written"),
}
BAD_FILES: dict[str, tuple[Callable[[Path], Path], str]] = {
    "under a file": (lambda t: _file(t) / "train.rrd", "notes.txt is a file, not a folder"),
    "a folder": (lambda t: t, "is a folder, not a file"),
    "in /proc": (lambda t: Path("/proc/ramvsnet-train.rrd"), "cannot be written"),
    "in /sys": (lambda t: Path("/sys/ramvsnet-train.rrd"), "cannot be written"),
}


def _snapshot(tmp: Path) -> list[str]:
    return sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*"))


def _one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str], path: Path, text: str) -> None:
    capsys.readouterr()
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"ramvsnet {argv[0]}: error: {path}") and text in lines[0], lines[0]
    assert "Traceback" not in captured.err


def _skip_without_pseudo_fs(path: Path) -> None:
    if str(path).startswith(("/proc", "/sys")) and not Path(str(path)[:5]).is_dir():
        pytest.skip(f"no {str(path)[:5]} on this system")


@pytest.mark.parametrize("name", list(BAD_FOLDERS))
def test_train_out_that_cannot_be_written(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    build, text = BAD_FOLDERS[name]
    out = build(tmp_path)
    _skip_without_pseudo_fs(out)
    before = _snapshot(tmp_path)
    _one_line_exit_2(["train", "--preset", "tiny", "--data", str(tmp_path / "no-data"), "--out", str(out),
                      "--max-steps", "1", "--quiet"], capsys, out, text)
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("name", list(BAD_FILES))
def test_train_rerun_that_cannot_be_written(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    """The run folder is good, the recording is not: refused before anything (config.json included) is written."""
    build, text = BAD_FILES[name]
    work = tmp_path / "work"
    work.mkdir()
    rerun = build(work)
    _skip_without_pseudo_fs(rerun)
    before = _snapshot(tmp_path)
    _one_line_exit_2(["train", "--preset", "tiny", "--data", str(tmp_path / "no-data"), "--out",
                      str(tmp_path / "run"), "--rerun", str(rerun), "--max-steps", "1", "--quiet"],
                     capsys, rerun, text)
    assert not (tmp_path / "run").exists() and _snapshot(tmp_path) == before


def test_train_rerun_refused_before_overwrite_deletes_the_previous_run(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.safetensors").write_bytes(b"previous run")
    rerun = _file(tmp_path) / "x.rrd"
    _one_line_exit_2(["train", "--preset", "tiny", "--data", str(tmp_path), "--out", str(run), "--overwrite",
                      "--rerun", str(rerun), "--quiet"], capsys, rerun, "is a file")
    assert (run / "checkpoint.safetensors").read_bytes() == b"previous run"


@pytest.mark.parametrize("name", list(BAD_FOLDERS))
def test_demo_out_that_cannot_be_written(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    build, text = BAD_FOLDERS[name]
    out = build(tmp_path)
    _skip_without_pseudo_fs(out)
    before = _snapshot(tmp_path)
    _one_line_exit_2(["demo", "--out", str(out), "--no-serve"], capsys, out, text)
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("kind", ["folder", "file"])
def test_good_paths_pass_and_leave_nothing(tmp_path: Path, kind: str) -> None:
    check = check_output_folder if kind == "folder" else check_output_file
    for path in (tmp_path / "new", tmp_path / "a" / "b" / "new", tmp_path / "exists"):
        if path.name == "exists":
            path.mkdir() if kind == "folder" else path.write_text("x")
        check(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists"]
    assert not any(p.name.startswith(".ramvsnet-probe-") for p in tmp_path.rglob("*"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_is_refused(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(InputError, match="cannot be written"):
            check_output_folder(locked / "run")
        with pytest.raises(InputError, match="cannot be written"):
            check_output_file(locked / "x.rrd", "--rerun")
    finally:
        locked.chmod(0o700)


@pytest.mark.parametrize("name", [n for n in BAD_FILES if n != "a folder"])
def test_record_out_that_cannot_be_written(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    """Checked before the run is read: one line naming the recording, nothing written."""
    build, text = BAD_FILES[name]
    out = build(tmp_path)
    _skip_without_pseudo_fs(out)
    before = _snapshot(tmp_path)
    _one_line_exit_2(["record", str(tmp_path / "no-run"), "--out", str(out)], capsys, out, text)
    assert _snapshot(tmp_path) == before
