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


@pytest.mark.filterwarnings("ignore:Queued a .* on a closed connection")  # the file for the gone client
def test_client_closed_mid_update_leaves_the_app_working(app: WorkbenchApp) -> None:
    """A client that sends θ changes (and a download request) and closes its socket at once, while the server is
    still re-fusing and pushing, leaves the server serving the next client."""
    app.set_view(0)
    for value in (0.2, 0.6, 0.35):
        leaving = _client(app)
        leaving.send("GuiUpdateMessage", uuid=_slider_uuid(leaving, "θ"), updates={"value": value})
        leaving.send("GuiUpdateMessage", uuid=app.download_buttons["depth"]._impl.uuid, updates={"value": True})
        leaving.close()  # gone before the update (and the file) reach it
    with _client(app) as client:
        client.send("GuiUpdateMessage", uuid=_slider_uuid(client, "θ"), updates={"value": 0.9})
        deadline_cloud = client.wait_for(
            lambda m: _is_current_cloud(m) and np.allclose(_points(m), app.viewer.cloud(
                0, 3, app.viewer.depth(0, 3, 0.9), app.settings.min_confidence, app.settings.color,
                app.settings.outlier_threshold).points), TIMEOUT)
        assert deadline_cloud is not None, "the next client got no update at θ = 0.9"
        assert app.settings.theta == pytest.approx(0.9)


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


def test_rrd_without_run_folder_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    recording = tmp_path / "run.rrd"
    recording.write_bytes(b"")
    assert main(["view", str(recording), "--port", str(_free_port())]) == 2
    _one_line_error(capsys, "ramvsnet replay")


def test_run_without_volumes_opens_with_the_volume_panels_off(run_path: Path, capsys: pytest.CaptureFixture[str],
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """``ramvsnet view`` on a run of ``infer`` without --save-volumes serves (no refusal) and says what adds the
    volumes; the GUI has the stored depth, the volume panels off, and a note naming the command."""
    from ramvsnet.cli import view_command
    from workbench.viewer import app as app_module

    novol = make_run(run_path.parent, volumes=False)
    opened: list[WorkbenchApp] = []
    original = app_module.WorkbenchApp.__init__

    def recording_init(self, *args, **kwargs) -> None:
        original(self, *args, **kwargs)
        opened.append(self)

    def interrupt(_seconds: float) -> None:  # the serve loop's sleep: stop as Ctrl-C would, after a look
        app = opened[0]
        with _client(app) as client:
            note = [m for m in client.messages if m.type == "GuiMarkdownMessage"
                    and "volume panels off" in m.fields["props"]["_markdown"]]
            assert note and "--save-volumes" in note[0].fields["props"]["_markdown"]
        app.pick_pixel(3.0, 4.0)  # a click changes nothing and raises nothing
        app.set_view(1)
        assert app.download("depth")[0] == f"00000001_theta{app.viewer.data.theta:.2f}.pfm"
        raise KeyboardInterrupt

    monkeypatch.setattr(app_module.WorkbenchApp, "__init__", recording_init)
    monkeypatch.setattr(view_command.time, "sleep", interrupt)
    assert main(["view", str(novol), "--port", str(_free_port())]) == 0
    out = capsys.readouterr().out
    assert f"ramvsnet infer {run_path.parent / 'scene'} --out {novol} --save-volumes" in out
    app = opened[0]
    assert not app.viewer.has_volumes
    for folder in (app.pixel_folder, app.planes_folder, app.slices_folder, app.diagnostics_folder):
        assert not folder.visible
    assert app.theta_slider.disabled and app.stage_dropdown.disabled and not app.kept_image.visible
    assert "--save-volumes" in app.volumes_md.content and app.volumes_md.visible
    assert "pass fusion" in app.count_md.content and "stored depth" in app.count_md.content
    np.testing.assert_array_equal(app.viewer.depth(0, 1, 0.5), app.viewer.view(0).depth)


def test_ab_between_a_run_with_and_one_without_volumes(run_path: Path) -> None:
    with_volumes = RunViewer(load_run_data(run_path))
    without = RunViewer(load_run_data(make_run(run_path.parent, volumes=False)))
    app = WorkbenchApp([with_volumes, without], port=0)
    try:
        assert app.pixel_folder.visible and app.settings.stage == 3
        app.set_run(1)
        assert not app.pixel_folder.visible and app.settings.stage == 1 and app.theta_slider.disabled
        app.set_run(0)
        assert app.pixel_folder.visible and app.settings.stage == 3 and not app.theta_slider.disabled
        assert not app.volumes_md.visible
    finally:
        app.stop()


def test_the_run_line_says_how_the_network_saw_the_images(run_path: Path, tmp_path: Path) -> None:
    """A plain run's line says nothing of the network; an --upscale 2 --upscale-at edges run's says where 2× applies
    (read from run.json, so a run written by infer shows it in the viewer)."""
    import json
    import shutil

    edges = tmp_path / "edges"
    shutil.copytree(run_path, edges)
    info = json.loads((edges / "run.json").read_text())
    (edges / "run.json").write_text(json.dumps({**info, "upscale": 2, "upscale_at": "edges"}))
    app = WorkbenchApp([RunViewer(load_run_data(run_path)), RunViewer(load_run_data(edges))], port=0)
    try:
        assert "network" not in app.info_md.content
        app.set_run(1)
        assert "network at 2× near depth edges" in app.info_md.content and "stage 1" in app.info_md.content
    finally:
        app.stop()


def test_rrd_resolves_to_its_recorded_run_folder(run_path: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from ramvsnet.cli import view_command

    recording = tmp_path / "run.rrd"
    recording.write_bytes(b"")
    monkeypatch.setattr(view_command, "_recorded_run_folder", lambda path: run_path)
    assert view_command._resolve_run(recording) == run_path
    assert view_command._resolve_run(run_path) == run_path
