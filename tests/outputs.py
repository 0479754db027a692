"""Helpers for tests of what a command leaves behind and prints: folder snapshots and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest


def folder_snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path → bytes) and every folder (→ b"<dir>")."""
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>") for p in folder.rglob("*")}


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The single line a command printed on stderr (fails if it printed more or none)."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def assert_check_refuses(capsys: pytest.CaptureFixture[str], status: int, file_name: str, text: str) -> None:
    """``ramvsnet check`` returned 2 and printed one error line naming ``file_name`` and saying ``text``, with no
    traceback and nothing on stdout."""
    assert status == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("ramvsnet check: error: ") and file_name in lines[0] and text in lines[0], lines[0]
    assert "Traceback" not in captured.err and captured.out == ""
