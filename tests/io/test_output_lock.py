"""``OUT.lock``: one writer per output; stale locks of dead processes are taken over; the lock never outlives
its block."""

from __future__ import annotations

import multiprocessing
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.io.output_lock import lock_path, output_lock


def test_lock_is_held_during_the_block_and_removed_after(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "run"
    with output_lock(out) as path:
        assert path == tmp_path / "sub" / "run.lock" and path.is_file()
        assert path.read_text().split() == [str(os.getpid()), socket.gethostname()]
        with pytest.raises(InputError) as info, output_lock(out):
            pass
        assert info.value.source == str(out) and f"process {os.getpid()}" in str(info.value)
    assert not path.exists()


def test_lock_is_removed_on_an_exception(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), output_lock(tmp_path / "run"):
        raise RuntimeError("boom")
    assert not lock_path(tmp_path / "run").exists()


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock_path(tmp_path / "run").write_text(f"{dead.pid} {socket.gethostname()}\n")
    with output_lock(tmp_path / "run") as path:
        assert path.read_text().split()[0] == str(os.getpid())
    assert not path.exists()


@pytest.mark.parametrize("content", ["", "garbage", "1 some-other-host"])
def test_unreadable_or_foreign_lock_counts_as_held(tmp_path: Path, content: str) -> None:
    lock_path(tmp_path / "run").write_text(content)
    with pytest.raises(InputError, match="is being written by"), output_lock(tmp_path / "run"):
        pass
    assert lock_path(tmp_path / "run").read_text() == content  # not ours to remove


def test_parent_that_is_a_file(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="cannot write here") as info, output_lock(tmp_path / "file" / "run"):
        pass
    assert info.value.source == str(tmp_path / "file" / "run")


def _hold(out: str, ready, release) -> None:  # runs in a child process
    with output_lock(out):
        ready.set()
        release.wait(60)


def test_a_second_process_is_refused_while_the_first_writes(tmp_path: Path) -> None:
    context = multiprocessing.get_context("spawn")
    ready, release = context.Event(), context.Event()
    child = context.Process(target=_hold, args=(str(tmp_path / "run"), ready, release))
    child.start()
    try:
        assert ready.wait(60)
        with pytest.raises(InputError, match=f"process {child.pid}"), output_lock(tmp_path / "run"):
            pass
    finally:
        release.set()
        child.join(60)
    with output_lock(tmp_path / "run"):  # free again once the first is done
        pass


def test_infer_refuses_an_output_another_infer_is_writing(plane_scene: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    with output_lock(out):  # stands for the first infer, still running
        assert main(["infer", str(plane_scene), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith(f"ramvsnet infer: error: {out}: is being written by process")
    assert sorted(p.name for p in tmp_path.iterdir()) == [plane_scene.name]


def test_infer_refuses_a_view_given_twice(plane_scene: Path, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["infer", str(plane_scene), "--out", str(out), "--only", "1", "2", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "ramvsnet infer: error: --only: view 1 given more than once" and not out.exists()
