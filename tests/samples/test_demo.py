"""The demo scene: small, deterministic, reusable."""

from __future__ import annotations

from pathlib import Path

import pytest

from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.samples import DEMO_CONFIG, write_demo_scene


def test_demo_scene_is_small_and_reused(tmp_path: Path) -> None:
    out = write_demo_scene(tmp_path / "demo")
    scene = load_scene_folder(out)
    assert len(scene.view_ids) == DEMO_CONFIG.views and 7 <= DEMO_CONFIG.views <= 10
    assert scene.image_size == (DEMO_CONFIG.height, DEMO_CONFIG.width) == (256, 320)
    stamp = (out / "images" / "00000000.png").stat().st_mtime_ns
    assert write_demo_scene(out) == out  # same generator and settings: kept as it is
    assert (out / "images" / "00000000.png").stat().st_mtime_ns == stamp


def test_demo_refuses_another_scene(tmp_path: Path) -> None:
    other = tmp_path / "other"
    (other / "images").mkdir(parents=True)
    with pytest.raises(InputError):
        write_demo_scene(other)
