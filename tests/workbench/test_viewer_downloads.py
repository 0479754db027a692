"""The "Downloads" folder: the bytes offered for points.ply, mesh.ply and the current view's depth as PFM, from the
payload function and through a real websocket client pressing the buttons."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.io.pfm import read_pfm
from ramvsnet.meshing.surface import TriangleMesh, write_mesh
from ramvsnet.pointcloud.ply import write_points
from tests.workbench.test_viewer_state import make_run, skewed
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.run_data import load_run_data
from workbench.viewer.state import RunViewer
from workbench.viewer.wire import WireClient

TIMEOUT = 10.0


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run with a points.ply and a mesh.ply next to its depth maps."""
    root = tmp_path_factory.mktemp("downloads")
    run = root / "run_with_ply"
    shutil.copytree(make_run(root), run)
    rng = np.random.default_rng(0)
    write_points(run / "points.ply", rng.normal(size=(50, 3)).astype(np.float32),
                 rng.integers(0, 255, (50, 3), dtype=np.uint8))
    write_mesh(run / "mesh.ply", TriangleMesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32),
                                              np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], np.int64)))
    return run


@pytest.fixture(scope="module")
def app(run_path: Path) -> Iterator[WorkbenchApp]:
    workbench = WorkbenchApp([RunViewer(skewed(load_run_data(run_path)))], port=0)
    yield workbench
    workbench.stop()


def _pfm_array(content: bytes) -> np.ndarray:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "depth.pfm"
        path.write_bytes(content)
        return read_pfm(path)


def test_ply_downloads_are_the_run_files(app: WorkbenchApp, run_path: Path) -> None:
    assert app.download("points") == (f"{run_path.name}_points.ply", (run_path / "points.ply").read_bytes())
    assert app.download("mesh") == (f"{run_path.name}_mesh.ply", (run_path / "mesh.ply").read_bytes())
    assert not app.download_buttons["points"].disabled and not app.download_buttons["mesh"].disabled


def test_depth_download_is_the_current_view_at_the_current_theta(app: WorkbenchApp) -> None:
    app.set_view(1)
    for theta in (0.1, 0.55):
        app.set_theta(theta)
        name, content = app.download("depth")
        assert name == f"00000001_theta{theta:.2f}.pfm"
        expected = app.viewer.depth(1, 3, theta)
        np.testing.assert_array_equal(_pfm_array(content), expected)  # float32, bit for bit
    assert not np.array_equal(_pfm_array(app.download("depth")[1]), app.viewer.depth(1, 3, 0.1))
    with pytest.raises(ValueError, match="unknown download"):
        app.download("volumes")


def test_a_run_without_ply_files_names_the_command(run_path: Path) -> None:
    bare = RunViewer(load_run_data(run_path.parent / "run_ramvsnet"))
    app = WorkbenchApp([bare], port=0)
    try:
        assert app.download_buttons["points"].disabled and app.download_buttons["mesh"].disabled
        with pytest.raises(FileNotFoundError, match="ramvsnet fuse"):
            app.download("points")
        with pytest.raises(FileNotFoundError, match="ramvsnet mesh"):
            app.download("mesh")
    finally:
        app.stop()


def _press(client: WireClient, button) -> tuple[str, bytes]:
    """Press a GUI button as the browser does and reassemble the file viser sends back."""
    seen = len(client.messages)
    client.send("GuiUpdateMessage", uuid=button._impl.uuid, updates={"value": True})
    start = client.wait_for(lambda m: m.type == "FileTransferStartDownload", TIMEOUT)
    assert start is not None, "no download started"

    def is_part(message) -> bool:
        return message.type == "FileTransferPart" and message.fields["transfer_uuid"] == start.fields["transfer_uuid"]

    parts: dict[int, bytes] = {}
    pending = [m for m in client.messages[seen:] if is_part(m)]  # parts that came in the start's frame
    while len(parts) < start.fields["part_count"]:
        part = pending.pop(0) if pending else client.wait_for(is_part, TIMEOUT)
        assert part is not None, "a part of the download is missing"
        content = part.fields["content"]
        parts[part.fields["part_index"]] = content.tobytes() if isinstance(content, np.ndarray) else bytes(content)
    content = b"".join(parts[i] for i in range(len(parts)))
    assert len(content) == start.fields["size_bytes"]
    return start.fields["filename"], content


def test_buttons_send_the_same_bytes_to_the_browser(app: WorkbenchApp) -> None:
    app.set_view(0)
    app.set_theta(0.3)
    with WireClient(f"ws://127.0.0.1:{app.port}") as client:
        client.receive(1.0)
        for kind in ("points", "mesh", "depth"):
            assert _press(client, app.download_buttons[kind]) == app.download(kind)
