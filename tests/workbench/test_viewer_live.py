"""The live app driven by a real websocket client speaking viser's protocol: θ brings new points, a click brings
curves, a client that leaves and returns finds the app working, and the command line's bad-input paths."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from tests.workbench.test_viewer_state import make_run, skewed
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.run_data import load_run_data
from workbench.viewer.state import RunViewer
from workbench.viewer.wire import WireClient, WireMessage

TIMEOUT = 10.0


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run(tmp_path_factory.mktemp("live"))


@pytest.fixture(scope="module")
def app(run_path: Path) -> Iterator[WorkbenchApp]:
    data = load_run_data(run_path)
    workbench = WorkbenchApp([RunViewer(skewed(data, seed=0)), RunViewer(skewed(data, seed=100))], port=0)
    yield workbench
    workbench.stop()


def _client(app: WorkbenchApp) -> WireClient:
    client = WireClient(f"ws://127.0.0.1:{app.port}")
    client.receive(1.0)  # the persistent scene and GUI
    return client


def _slider_uuid(client: WireClient, label_start: str) -> str:
    sliders = [m for m in client.messages if m.type == "GuiSliderMessage"
               and m.fields["props"]["label"].startswith(label_start)]
    assert sliders, f"no slider {label_start!r} among {len(client.messages)} messages"
    return sliders[-1].fields["uuid"]


def _is_current_cloud(message: WireMessage) -> bool:
    return message.type == "PointCloudMessage" and message.fields["name"] == "/cloud/current"


def _points(message: WireMessage) -> np.ndarray:
    return np.asarray(message.fields["props"]["points"], dtype=np.float32).reshape(-1, 3)


def test_theta_change_from_the_client_brings_new_geometry(app: WorkbenchApp) -> None:
    app.set_view(0)
    with _client(app) as client:
        before = [m for m in client.messages if _is_current_cloud(m)][-1]
        client.send("GuiUpdateMessage", uuid=_slider_uuid(client, "θ"), updates={"value": 0.05})
        after = client.wait_for(_is_current_cloud, TIMEOUT)
        assert after is not None, "no point-cloud update after the θ change"
        assert app.settings.theta == pytest.approx(0.05)
        viewer = app.viewer
        expected = viewer.cloud(0, 3, viewer.depth(0, 3, 0.05), app.settings.min_confidence, app.settings.color,
                                app.settings.outlier_threshold)
        np.testing.assert_array_equal(_points(after), expected.points)
        assert np.abs(_points(after) - _points(before)).max() > 1e-3  # new geometry, not a resend
        client.receive(0.5)
        assert "θ = 0.05" in app.count_md.content


def test_click_on_the_image_brings_curves(app: WorkbenchApp) -> None:
    app.set_view(1)
    plane = app.viewer.frustum(1)
    u, v = 20.0, 10.0
    k = app.viewer.view(1).intrinsic
    target = plane.position + plane.rotation @ (plane.plane_depth * np.linalg.inv(k) @ np.array([u, v, 1.0]))
    origin = plane.position - 3.0 * plane.plane_depth * plane.rotation[:, 2]
    with _client(app) as client:
        plot_uuid = app.curves_plot._impl.uuid
        client.send("ScenePointerMessage", event_type="click", ray_origin=tuple(map(float, origin)),
                    ray_direction=tuple(map(float, target - origin)), screen_pos=((0.5, 0.5),), modifier=None)
        update = client.wait_for(lambda m: m.type == "GuiUpdateMessage" and m.fields["uuid"] == plot_uuid, TIMEOUT)
        assert update is not None, "no curves after the click"
    # centred principal point in the plane scene: the drawn image and K agree
    assert app.settings.pixel == pytest.approx((u, v), abs=0.6)
    assert [len(c.prob) for c in app.last_curves] == [8, 4, 4]
    assert app.last_curves[-1].pixel == (round(u), round(v))


def test_client_that_leaves_and_returns_finds_the_app_working(app: WorkbenchApp) -> None:
    app.set_view(0)
    first = _client(app)
    first.close()
    with _client(app) as client:
        client.send("GuiUpdateMessage", uuid=_slider_uuid(client, "θ"), updates={"value": 0.8})
        assert client.wait_for(_is_current_cloud, TIMEOUT) is not None
        assert app.settings.theta == pytest.approx(0.8)


def test_ab_switch_and_controls(app: WorkbenchApp) -> None:
    app.set_view(2)
    app.set_theta(0.3)
    points_a = app.viewer.cloud(2, 3, app.viewer.depth(2, 3, 0.3), 0.0, app.settings.color, None).points
    app.set_run(1)
    points_b = app.viewer.cloud(2, 3, app.viewer.depth(2, 3, 0.3), 0.0, app.settings.color, None).points
    assert app.viewer is app.runs[1] and np.abs(points_a - points_b).max() > 1e-3
    app.set_run(0)
    app.set_stage(1)
    assert app.settings.point_count == 12 * 16
    app.set_max_points(100)
    assert app.settings.point_count <= 100
    app.set_max_points(1_000_000)
    app.set_stage(3)
    app.set_min_confidence(1.1)
    assert app.settings.point_count == 0
    app.set_min_confidence(0.0)
    app.set_plane(3)
    app.set_slice("column", 5)
    app.set_show_mesh(True)  # no mesh.ply: nothing to show, no error


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _one_line_error(capsys: pytest.CaptureFixture[str], *words: str) -> None:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in words:
        assert word in err


def test_port_in_use_is_one_line_and_exit_2(run_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["view", str(run_path), "--port", str(port)]) == 2
    _one_line_error(capsys, "--port", str(port))


def test_rrd_and_missing_volumes_are_one_line_and_exit_2(run_path: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    recording = tmp_path / "run.rrd"
    recording.write_bytes(b"")
    assert main(["view", str(recording), "--port", str(_free_port())]) == 2
    _one_line_error(capsys, "ramvsnet replay")
    novol = make_run(run_path.parent, volumes=False)
    assert main(["view", str(novol), "--port", str(_free_port())]) == 2
    _one_line_error(capsys, "--save-volumes")


def test_rrd_resolves_to_its_recorded_run_folder(run_path: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from ramvsnet.cli import view_command

    recording = tmp_path / "run.rrd"
    recording.write_bytes(b"")
    monkeypatch.setattr(view_command, "_recorded_run_folder", lambda path: run_path)
    assert view_command._resolve_run(recording) == run_path
    assert view_command._resolve_run(run_path) == run_path
