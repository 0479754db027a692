"""Temporary names carry their writer's pid; the next writer sweeps those of killed writers, and only those."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ramvsnet.io.atomic import atomic_directory, atomic_path
from ramvsnet.io.temp_names import is_stale, owned_prefix, pid_running, sweep_stale
from ramvsnet.synth.destination import STAGING_PREFIX, build_scene_folder


@pytest.fixture(scope="module")
def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert not pid_running(child.pid)
    return child.pid


def _tag() -> str:
    return owned_prefix("").split("-")[1]  # "<pid>-<host>-" → host tag


def _leftover(folder: Path, prefix: str, pid: int, host: str | None = None, suffix: str = "",
              is_dir: bool = True) -> Path:
    path = folder / f"{prefix}{pid}-{host or _tag()}-abc123{suffix}"
    if is_dir:
        (path / "depth").mkdir(parents=True)
        (path / "depth" / "00000000.pfm").write_bytes(b"half written")
    else:
        path.write_bytes(b"half written")
    return path


def test_owned_prefix_names_this_process() -> None:
    prefix = owned_prefix("run.tmp-")
    assert prefix.startswith(f"run.tmp-{os.getpid()}-") and is_stale(prefix + "x", "run.tmp-") is False


# which leftovers a sweep removes: (pid is dead?, same host?, name has an owner?) → removed
CASES = {
    "dead writer of this host": ("dead", True, True),
    "live writer (this process)": ("self", True, False),
    "live writer (pid 1)": ("init", True, False),
    "writer of another host": ("dead", False, False),
}


@pytest.mark.parametrize("name", list(CASES))
def test_sweep_removes_only_leftovers_of_dead_writers_of_this_host(tmp_path: Path, dead_pid: int, name: str) -> None:
    who, same_host, removed = CASES[name]
    pid = {"dead": dead_pid, "self": os.getpid(), "init": 1}[who]
    path = _leftover(tmp_path, "run.tmp-", pid, None if same_host else "0badc0de")
    legacy = tmp_path / "run.tmp-umjl9zk9"  # an older version's name: its owner cannot be told
    legacy.mkdir()
    assert sweep_stale(tmp_path, "run.tmp-") == ([path] if removed else [])
    assert path.exists() is not removed and legacy.is_dir()


def test_atomic_directory_sweeps_a_killed_writers_folder(tmp_path: Path, dead_pid: int) -> None:
    stale = _leftover(tmp_path, "run.tmp-", dead_pid)
    other = _leftover(tmp_path, "other.tmp-", dead_pid)  # another output's: left to its own writer
    with atomic_directory(tmp_path / "run") as tmp:
        (tmp / "run.json").write_text("{}")
    assert not stale.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["run", other.name])


def test_atomic_directory_puts_back_what_a_killed_writer_left_aside(tmp_path: Path, dead_pid: int) -> None:
    """Killed between renaming the old output aside and the new one in: the old one comes back before the new
    write starts (so a failing new write leaves the previous output in place)."""
    aside = tmp_path / f"run.old-{dead_pid}-{_tag()}-abc123"
    (aside / "run").mkdir(parents=True)
    (aside / "run" / "run.json").write_text("previous")
    with pytest.raises(RuntimeError), atomic_directory(tmp_path / "run"):
        raise RuntimeError("the new write fails")
    assert (tmp_path / "run" / "run.json").read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_atomic_path_sweeps_a_killed_writers_file(tmp_path: Path, dead_pid: int) -> None:
    stale = _leftover(tmp_path, ".checkpoint.tmp-", dead_pid, suffix=".safetensors", is_dir=False)
    with atomic_path(tmp_path / "checkpoint.safetensors") as tmp:
        tmp.write_bytes(b"new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.safetensors"] and not stale.exists()


def test_interrupt_removes_the_temporary_folder_and_keeps_the_old_output(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text("previous")
    with pytest.raises(KeyboardInterrupt), atomic_directory(tmp_path / "run") as tmp:
        (tmp / "run.json").write_text("new, unfinished")
        raise KeyboardInterrupt
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
    assert (tmp_path / "run" / "run.json").read_text() == "previous"


def test_scene_staging_of_a_killed_writer_is_swept(tmp_path: Path, dead_pid: int) -> None:
    stale = _leftover(tmp_path, STAGING_PREFIX, dead_pid)
    build_scene_folder(tmp_path / "scene", lambda folder: (folder / "pair.txt").write_text("0\n"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene"] and not stale.exists()


def test_scene_staging_is_removed_on_interrupt(tmp_path: Path) -> None:
    def fill(folder: Path) -> None:
        (folder / "pair.txt").write_text("0\n")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_scene_folder(tmp_path / "scene", fill)
    assert list(tmp_path.iterdir()) == []
