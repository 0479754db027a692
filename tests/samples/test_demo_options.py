"""``ramvsnet demo``: a bad --port or --host fails at once, before minutes of work, in one line."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from ramvsnet.cli import main


def _demo_fails_fast(tmp_path: Path, capsys: pytest.CaptureFixture[str], *options: str) -> str:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), *options]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ramvsnet demo: error: "), captured.err
    assert not out.exists() and captured.out == ""
    return lines[0]


@pytest.mark.parametrize("options", [("--port", "70000"), ("--port", "-1"), ("--no-serve", "--port", "70000")])
def test_port_out_of_range(tmp_path: Path, capsys: pytest.CaptureFixture[str], options: tuple[str, ...]) -> None:
    assert "--port: " in _demo_fails_fast(tmp_path, capsys, *options)


def test_port_in_use(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert "is not available" in _demo_fails_fast(tmp_path, capsys, "--port", str(port))


def test_host_not_of_this_machine(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "--host: " in _demo_fails_fast(tmp_path, capsys, "--host", "192.0.2.1", "--port", "0")
