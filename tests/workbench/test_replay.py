"""``ramvsnet replay`` checks its file and ports, then serves Rerun's web viewer on 127.0.0.1 only."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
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


def test_serves_the_web_viewer_on_loopback_only(recording_file: Path) -> None:
    port, grpc_port = _free_port(), _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "ramvsnet", "replay", str(recording_file), "--port", str(port),
                             "--grpc-port", str(grpc_port)], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        status, deadline = None, time.monotonic() + 9.0
        while status is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1) as response:
                    status = response.status
            except OSError:
                time.sleep(0.2)
        assert status == 200, proc.stderr.read().decode() if proc.poll() is not None else "no answer"
        # Bound to 127.0.0.1, not to every interface: another loopback address is refused.
        with pytest.raises(OSError), socket.create_connection(("127.0.0.2", port), timeout=1):
            pass
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
    with socket.socket() as probe:  # the viewer child is gone with it
        probe.bind(("127.0.0.1", port))
