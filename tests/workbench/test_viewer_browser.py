"""A headless Chromium loads the live app and renders something (a WebGL canvas with points, the GUI panel)."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.io.images import read_image
from tests.workbench.test_viewer_state import make_run
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.run_data import load_run_data
from workbench.viewer.state import RunViewer

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)")


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WorkbenchApp]:
    workbench = WorkbenchApp([RunViewer(load_run_data(make_run(tmp_path_factory.mktemp("browser"))))], port=0)
    yield workbench
    workbench.stop()


def test_headless_screenshot_is_not_blank(app: WorkbenchApp, tmp_path: Path) -> None:
    shot = tmp_path / "shot.png"
    command = [CHROMIUM, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
               "--disable-background-networking", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
               "--virtual-time-budget=8000", f"--screenshot={shot}", "--window-size=1280,800", app.url]
    subprocess.run(command, check=True, capture_output=True, timeout=120)
    image = read_image(shot).astype(np.float32)
    assert image.shape[:2] == (800, 1280)
    assert image.std() > 10.0, "the page is a flat colour"
    scene = image[:, :900]  # the 3D canvas (the GUI panel sits on the right)
    background = np.median(scene.reshape(-1, 3), axis=0)
    drawn = (np.abs(scene - background).max(axis=2) > 30).mean()
    assert drawn > 0.01, f"only {drawn:.2%} of the 3D view differs from its background: nothing rendered"
