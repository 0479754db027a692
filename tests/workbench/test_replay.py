"""``ramvsnet replay`` checks its file and ports, then serves Rerun's web viewer on 127.0.0.1 only, sitting still
when idle; a truncated recording or one from another Rerun version is one line."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from ramvsnet.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def recording_file(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.rrd"
    rec = rr.RecordingStream("ramvsnet")
    rec.save(path)
    rec.log("world/points", rr.Points3D(np.zeros((3, 3))), static=True)
    rec.flush()
    rec.disconnect()
    return path


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def _rewrite_version(source: Path, target: Path, minor: int) -> Path:
    """``source`` with the writer version in its stream header set to 0.``minor``.0 (bytes 4..8: major, minor,
    patch, meta)."""
    data = bytearray(source.read_bytes())
    assert data[:4] == b"RRF2"
    data[4:8] = bytes([0, minor, 0, 0])
    target.write_bytes(bytes(data))
    return target


def test_truncated_recording_is_one_line_without_rerun_warning(recording_file: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(recording_file.read_bytes()[:-40])  # the footer and the end of the last frame are gone
    assert main(["replay", str(cut)]) == 2
    line = _error_line(capsys)  # one line on stderr: no RerunWarning about a "legacy format" before it
    assert str(cut) in line and "truncated or damaged" in line


@pytest.mark.parametrize(("minor", "words"), [(20, "reads recordings from 0.23 on"), (99, "newer than this")])
def test_other_rerun_version_is_one_line_naming_both(recording_file: Path, tmp_path: Path, minor: int, words: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    foreign = _rewrite_version(recording_file, tmp_path / f"v{minor}.rrd", minor)
    assert main(["replay", str(foreign)]) == 2
    line = _error_line(capsys)
    assert str(foreign) in line and f"Rerun 0.{minor}.0" in line and f"rerun-sdk {rr.__version__}" in line
    assert words in line


def test_refuses_files_that_are_not_recordings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = tmp_path / "notes.rrd"
    text.write_text("not a recording\n")
    assert main(["replay", str(text)]) == 2
    assert "not a Rerun recording" in _error_line(capsys)
    assert main(["replay", str(tmp_path / "missing.rrd")]) == 2
    assert "no such recording" in _error_line(capsys)


def test_port_in_use_is_one_line(recording_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["replay", str(recording_file), "--port", str(port), "--grpc-port", str(_free_port())]) == 2
        assert f"127.0.0.1:{port}" in _error_line(capsys)


def _tree_cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of ``pid`` and its children, from /proc (psutil is not a dependency)."""
    tick = os.sysconf("SC_CLK_TCK")
    pids, queue = [], [pid]
    while queue:
        current = queue.pop()
        pids.append(current)
        children = Path(f"/proc/{current}/task/{current}/children")
        if children.is_file():
            queue += [int(child) for child in children.read_text().split()]
    total = 0
    for each in pids:
        try:
            fields = Path(f"/proc/{each}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15 of proc(5))
    return total / tick


@pytest.fixture
def served(recording_file: Path) -> Iterator[tuple[subprocess.Popen, int, str]]:
    """``ramvsnet replay`` in a child process: (process, web port, printed line)."""
    port, grpc_port = _free_port(), _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "ramvsnet", "replay", str(recording_file), "--port", str(port),
                             "--grpc-port", str(grpc_port)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()  # printed once the recording is in the server
        assert line.startswith("serving"), proc.stderr.read() if proc.poll() is not None else line
        yield proc, port, line
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
    with socket.socket() as probe:  # the viewer child is gone with it
        probe.bind(("127.0.0.1", port))


def test_serves_the_web_viewer_on_loopback_only(served: tuple[subprocess.Popen, int, str]) -> None:
    proc, port, line = served
    status, deadline = None, time.monotonic() + 9.0
    while status is None and time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1) as response:
                status = response.status
        except OSError:
            time.sleep(0.2)
    assert status == 200
    # The printed address asks for WebGL: the web viewer's WebGPU default crashes in browsers without WebGPU.
    assert f"http://127.0.0.1:{port}/?url=" in line and line.split()[-4].endswith("&renderer=webgl")
    # Bound to 127.0.0.1, not to every interface: another loopback address is refused.
    with pytest.raises(OSError), socket.create_connection(("127.0.0.2", port), timeout=1):
        pass


def test_idle_server_sits_still(served: tuple[subprocess.Popen, int, str]) -> None:
    """The whole process tree (ramvsnet and the rerun server) uses under 5 % of a core over 20 s when idle."""
    proc, _, _ = served
    time.sleep(1.0)  # let the streamer's exit settle
    before, start = _tree_cpu_seconds(proc.pid), time.monotonic()
    time.sleep(20.0)
    used, elapsed = _tree_cpu_seconds(proc.pid) - before, time.monotonic() - start
    assert used / elapsed < 0.05, f"{used:.2f} s of CPU in {elapsed:.1f} s ({100 * used / elapsed:.0f} % of a core)"
