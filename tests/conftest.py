"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.scene_factory import write_plane_scene


@pytest.fixture
def plane_scene(tmp_path: Path) -> Path:
    """A valid 3-view 64×80 plane scene folder (see tests/scene_factory.py)."""
    return write_plane_scene(tmp_path / "plane")
