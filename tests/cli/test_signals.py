"""SIGTERM mid-run: ``infer`` and ``synth`` remove their temporary folders (and infer its lock) and exit 143 with
one line; after a SIGKILL, the next run sweeps what the killed one left. Real subprocesses, signalled as soon as
their temporary folder appears (a few seconds each)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.scene_factory import write_plane_scene

REPO = Path(__file__).resolve().parents[2]


def _start(*argv: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen([sys.executable, "-m", "ramvsnet", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _signal_when(child: subprocess.Popen[str], ready: Callable[[], bool], signum: int,
                 timeout_s: float = 120.0) -> tuple[int, str]:
    """Send ``signum`` once ``ready()`` holds; (exit status, stderr)."""
    deadline = time.monotonic() + timeout_s
    while not ready():
        if child.poll() is not None:
            pytest.fail(f"the command ended before it was signalled: {child.communicate()[1]}")
        if time.monotonic() > deadline:
            child.kill()
            pytest.fail("the temporary folder never appeared")
        time.sleep(0.02)
    child.send_signal(signum)
    _, err = child.communicate(timeout=120)
    return child.returncode, err


def _run_temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if ".tmp-" in p.name or ".old-" in p.name or p.name.endswith(".lock")]


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A plane scene with enough views that inference runs for several seconds."""
    return write_plane_scene(tmp_path_factory.mktemp("signals") / "plane", num_views=8)


def _infer_started(work: Path) -> Callable[[], bool]:
    def ready() -> bool:  # the temporary run folder holds the first depth map: the network is running
        return any((p / "depth").is_dir() for p in work.glob("run.tmp-*"))
    return ready


def test_sigterm_during_infer_leaves_nothing(scene: Path, tmp_path: Path) -> None:
    child = _start("infer", str(scene), "--out", str(tmp_path / "run"), "--quiet", "--views", "3")
    status, err = _signal_when(child, _infer_started(tmp_path), signal.SIGTERM)
    assert status == 128 + signal.SIGTERM and err.strip().splitlines() == ["ramvsnet infer: terminated"], err
    assert list(tmp_path.iterdir()) == []


def test_run_after_a_sigkilled_infer_sweeps_its_leftovers(scene: Path, tmp_path: Path) -> None:
    child = _start("infer", str(scene), "--out", str(tmp_path / "run"), "--quiet", "--views", "3")
    status, _ = _signal_when(child, _infer_started(tmp_path), signal.SIGKILL)
    assert status == -signal.SIGKILL and _run_temporaries(tmp_path)  # the lock and the temporary folder
    again = _start("infer", str(scene), "--out", str(tmp_path / "run"), "--quiet", "--views", "3",
                   "--only", "0")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def _synth_started(out: Path) -> Callable[[], bool]:
    def ready() -> bool:  # the staging folder holds the scene being rendered
        return out.is_dir() and any(any(p.iterdir()) for p in out.glob(".ramvsnet-staging-*"))
    return ready


def test_sigterm_during_synth_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "scenes"
    child = _start("synth", str(out), "--scenes", "1", "--views", "16", "--height", "64", "--width", "96",
                   "--quiet")
    status, err = _signal_when(child, _synth_started(out), signal.SIGTERM)
    assert status == 128 + signal.SIGTERM and err.strip().splitlines() == ["ramvsnet synth: terminated"], err
    assert list(tmp_path.iterdir()) == []  # the new, empty output folder is removed too


def test_synth_after_a_sigkilled_synth_sweeps_its_staging(tmp_path: Path) -> None:
    out = tmp_path / "scenes"
    child = _start("synth", str(out), "--scenes", "1", "--views", "16", "--height", "64", "--width", "96",
                   "--quiet")
    status, _ = _signal_when(child, _synth_started(out), signal.SIGKILL)
    assert status == -signal.SIGKILL and list(out.glob(".ramvsnet-staging-*"))
    again = _start("synth", str(out), "--scenes", "1", "--views", "3", "--height", "64", "--width", "96",
                   "--quiet")
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["scene_0000"]
