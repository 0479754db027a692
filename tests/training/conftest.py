"""Training tests run on one thread: the CI box has 2 shared cores and oversubscription costs more than it gives."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tests.scene_factory import write_plane_scene


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def tiny_scene(tmp_path: Path) -> Path:
    """A 3-view 64×80 plane scene: 3 training items, so the tiny preset runs 3 steps per epoch."""
    return write_plane_scene(tmp_path / "plane", num_views=3, height=64, width=80)
