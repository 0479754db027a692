"""``write_run``: another network's arrays become a run folder that ``fuse``, ``record`` and ``view`` open, with
and without distance volumes; bad arrays are one InputError naming the view and the field."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.inference import ForeignStage, ForeignView, write_run
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.io.images import read_image
from ramvsnet.io.pair_file import read_pair_file
from tests.scene_factory import write_plane_scene
from workbench.recording import layout
from workbench.recording.reader import read_contents, read_tensors

HEIGHT, WIDTH, DEPTH = 48, 64, 600.0
PLANES = (8, 4, 4)
GRIDS = [(12, 16), (24, 32), (48, 64)]


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_plane_scene(tmp_path_factory.mktemp("foreign") / "scene", num_views=3, height=HEIGHT, width=WIDTH,
                             depth=DEPTH, regions=True)


def stand_in_views(scene: Path, distance: bool = False, seed: int = 0) -> list[ForeignView]:
    """What a cascade network of another code base would hand over for the plane scene: per stage a probability
    peaked near the plane (plus noise), hypotheses narrowing around it, optionally a distance volume."""
    rng = np.random.default_rng(seed)
    folder = load_scene_folder(scene)
    views = []
    for view_id in folder.view_ids:
        sv = folder.views[view_id]
        stages = []
        for (h, w), planes, half in zip(GRIDS, PLANES, (120.0, 20.0, 5.0)):
            offsets = np.linspace(-half, half, planes)
            hyp = DEPTH + 1.0 + offsets[:, None, None] + np.zeros((planes, h, w))
            logits = -((hyp - DEPTH) / (2 * half / planes)) ** 2 + rng.normal(scale=0.3, size=hyp.shape)
            prob = np.exp(logits - logits.max(0))
            prob /= prob.sum(0)
            sdf = np.tanh((DEPTH - hyp) / (4 * half / planes)) if distance else None
            stages.append(ForeignStage(prob=prob.astype(np.float32), hypotheses=hyp.astype(np.float32),
                                       distance=None if sdf is None else sdf.astype(np.float32)))
        last = stages[-1]
        depth = (last.prob * last.hypotheses).sum(0)  # the expectation (θ = 1 keeps every plane: also with S)
        views.append(ForeignView(view_id=view_id, image=sv.load_image(), intrinsics=sv.cam.intrinsic,
                                 extrinsics=sv.cam.extrinsic, depth=depth.astype(np.float32),
                                 confidence=last.prob.max(0).astype(np.float32), stages=stages,
                                 sources=[s for s, _ in folder.pairs[view_id]]))
    return views


@pytest.fixture(scope="module")
def plain_run(scene: Path) -> Path:
    return write_run(scene.parent / "plain", stand_in_views(scene), model_name="standin", scene=scene).root


@pytest.fixture(scope="module")
def distance_run(scene: Path) -> Path:
    return write_run(scene.parent / "distance", stand_in_views(scene, distance=True), model_name="standin-sdf",
                     scene=scene, volume_dtype="float32").root


def test_run_folder_holds_the_arrays(scene: Path, plain_run: Path) -> None:
    run = RunFolder.open(plain_run)
    info = run.info()
    views = stand_in_views(scene)
    assert info.model == "standin" and info.theta == 1.0 and info.view_ids == [0, 1, 2]
    assert info.size == (HEIGHT, WIDTH) and info.save_volumes
    assert info.model_config["num_hypotheses"] == list(PLANES) and info.model_config["distance_branch"] is False
    pairs = read_pair_file(run.pair_path)
    assert [s for s, _ in pairs[1]] == list(views[1].sources)
    for view in views:
        np.testing.assert_array_equal(run.read_depth(view.view_id), view.depth)
        np.testing.assert_array_equal(run.read_confidence(view.view_id), view.confidence)
        np.testing.assert_array_equal(read_image(run.image_path(view.view_id)), view.image)
        cam = run.read_cam(view.view_id)
        np.testing.assert_allclose(cam.intrinsic, view.intrinsics)
        np.testing.assert_allclose(cam.extrinsic, view.extrinsics)
        stages = run.read_volumes(view.view_id)
        assert [s.prob.shape for s in stages] == [(d, *g) for d, g in zip(PLANES, GRIDS)]
        assert all(s.sdf is None for s in stages)
        for stored, given in zip(stages, view.stages):
            np.testing.assert_allclose(stored.prob, given.prob, atol=1e-3)  # float16 storage
            np.testing.assert_array_equal(stored.hypotheses, given.hypotheses)


def test_distance_run_records_theta_and_distance(distance_run: Path) -> None:
    run = RunFolder.open(distance_run)
    assert run.info().model_config["distance_branch"] is True
    assert all(s.sdf is not None for s in run.read_volumes(0))


def test_plain_run_fuses_and_refuses_theta_in_one_line(plain_run: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    run_dir = tmp_path / "run"
    shutil.copytree(plain_run, run_dir)
    assert main(["fuse", str(run_dir), "--min-views", "1", "--conf", "0", "--quiet"]) == 0
    assert (run_dir / "points.ply").is_file()
    capsys.readouterr()
    assert main(["fuse", str(run_dir), "--theta", "0.5", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "θ does not apply" in err


@pytest.mark.parametrize("which", ["plain", "distance"])
def test_record_opens_the_run(which: str, plain_run: Path, distance_run: Path, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = plain_run if which == "plain" else distance_run
    out = tmp_path / f"{which}.rrd"
    assert main(["record", str(run_dir), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    entities = read_contents(out).entities
    for view in (0, 1, 2):
        assert "Pinhole:image_from_camera" in entities[layout.camera(view)].components
        assert "DepthImage:buffer" in entities[layout.camera_child(view, "gt_depth")].components
        assert entities[layout.volume(view, "prob")].times == {"stage": [1, 2, 3], "view": [view]}
        assert (layout.volume(view, "sdf") in entities) is (which == "distance")
    tensors = read_tensors(out, layout.volume(0, "prob"))
    assert [tensors[s].shape for s in (1, 2, 3)] == [(d, *g) for d, g in zip(PLANES, GRIDS)]
    assert ("no distance volumes" in printed) is (which == "plain")


def _slider(messages: list, label: str) -> dict:
    sliders = [m for m in messages if m.type == "GuiSliderMessage" and m.fields["props"]["label"].startswith(label)]
    assert sliders, f"no slider {label!r}"
    return sliders[-1].fields


@pytest.fixture
def app_of(plain_run: Path, distance_run: Path) -> Iterator:
    from workbench.viewer.app import WorkbenchApp
    from workbench.viewer.run_data import load_run_data
    from workbench.viewer.state import RunViewer

    apps = []

    def start(*names: str):
        paths = {"plain": plain_run, "distance": distance_run}
        app = WorkbenchApp([RunViewer(load_run_data(paths[n])) for n in names], port=0)
        apps.append(app)
        return app

    yield start
    for app in apps:
        app.stop()


def test_view_opens_runs_with_and_without_distance(app_of) -> None:
    from workbench.viewer.wire import WireClient

    app = app_of("plain", "distance")
    with WireClient(f"ws://127.0.0.1:{app.port}") as client:
        client.receive(1.0)
        slider = _slider(client.messages, "θ")
        assert slider["props"]["disabled"] is True  # run A has no distance volumes
        notes = [m for m in client.messages if m.type == "GuiMarkdownMessage"
                 and "θ does not apply" in str(m.fields["props"])]
        assert notes, "no note saying that θ does not apply"
    assert app.plane_s_image.visible is False
    assert all(c.sdf is None for c in app.last_curves)
    assert "no distance volumes" in app.info_md.content
    expected = app.viewer.depth(0, 3, 0.1)
    np.testing.assert_allclose(expected, app.viewer.view(0).depth, rtol=2e-4)  # the expectation = the stored depth
    app.set_run(1)  # B has distance volumes: θ applies again
    assert app.theta_slider.disabled is False and app.theta_note.content == ""
    assert app.plane_s_image.visible is True
    assert all(c.sdf is not None for c in app.last_curves)
    app.set_theta(0.3)
    app.set_run(0)
    app.set_plane(2)
    app.set_slice("column", 3)
    app.pick_pixel(10.0, 20.0)
    assert app.settings.point_count > 0


@pytest.mark.parametrize(("change", "words"), [
    (lambda v: dataclasses.replace(v[1], depth=np.zeros((HEIGHT, WIDTH + 1))), ("view 1", "depth", "shape")),
    (lambda v: dataclasses.replace(v[2], confidence=np.full((HEIGHT, WIDTH), np.nan)),
     ("view 2", "confidence", "NaN")),
    (lambda v: dataclasses.replace(v[1], stages=[*v[1].stages[:2], dataclasses.replace(
        v[1].stages[2], prob=np.where(np.arange(4)[:, None, None] == 0, np.nan, v[1].stages[2].prob))]),
     ("view 1", "stages[2].prob", "NaN")),
    (lambda v: dataclasses.replace(v[0], stages=[dataclasses.replace(v[0].stages[0], prob=v[0].stages[0].prob[:, :-1])
                                                 , *v[0].stages[1:]]), ("view 0", "stages[0].prob", "shape")),
    (lambda v: dataclasses.replace(v[1], stages=[dataclasses.replace(v[1].stages[0], prob=v[1].stages[0].prob[:-1]),
                                                 *v[1].stages[1:]]), ("view 1", "stages[0].prob", "shape")),
    (lambda v: dataclasses.replace(v[0], stages=[dataclasses.replace(v[0].stages[0], prob=2 * v[0].stages[0].prob),
                                                 *v[0].stages[1:]]), ("view 0", "stages[0].prob", "sum to 1")),
    (lambda v: dataclasses.replace(v[0], stages=[dataclasses.replace(
        v[0].stages[0], hypotheses=v[0].stages[0].hypotheses[::-1].copy()), *v[0].stages[1:]]),
     ("view 0", "stages[0].hypotheses", "increase")),
    (lambda v: dataclasses.replace(v[2], stages=[v[2].stages[0], dataclasses.replace(
        v[2].stages[1], distance=np.zeros((4, 24, 32))), v[2].stages[2]]), ("view 0", "stages[0].distance", "missing")),
    (lambda v: dataclasses.replace(v[1], extrinsics=np.full((4, 4), np.inf)), ("view 1", "extrinsics", "NaN")),
    (lambda v: dataclasses.replace(v[1], intrinsics=np.eye(4)), ("view 1", "intrinsics", "shape")),
    (lambda v: dataclasses.replace(v[0], sources=[1, 7]), ("view 0", "sources", "[7]")),
    (lambda v: dataclasses.replace(v[1], stages=v[1].stages[1:]), ("view 1", "stages", "2 stages")),
    (lambda v: dataclasses.replace(v[2], image=np.zeros((HEIGHT, WIDTH, 4), np.uint8)), ("view 2", "image", "shape")),
])
def test_bad_arrays_are_one_input_error(scene: Path, tmp_path: Path, change, words: tuple[str, ...]) -> None:
    views = stand_in_views(scene)
    bad = change(views)
    views = [bad if v.view_id == bad.view_id else v for v in views]
    with pytest.raises(InputError) as caught:
        write_run(tmp_path / "run", views, model_name="standin")
    message = str(caught.value)
    assert len(message.splitlines()) == 1
    for word in words:
        assert word in message, message
    assert not (tmp_path / "run").exists()
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_theta_without_distance_and_existing_folder_are_refused(scene: Path, plain_run: Path,
                                                                tmp_path: Path) -> None:
    with pytest.raises(InputError, match="θ does not apply"):
        write_run(tmp_path / "run", stand_in_views(scene), model_name="standin", theta=0.5)
    with pytest.raises(InputError, match="already exists"):
        write_run(plain_run, stand_in_views(scene), model_name="standin")
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "notes.txt").write_text("keep")
    with pytest.raises(InputError, match="not a run folder"):
        write_run(tmp_path / "precious", stand_in_views(scene), model_name="standin", overwrite=True)
    again = write_run(tmp_path / "run", stand_in_views(scene, seed=1), model_name="standin")
    write_run(again.root, stand_in_views(scene, seed=2), model_name="standin", overwrite=True)
    assert RunFolder.open(again.root).info().view_ids == [0, 1, 2]


def test_depth_that_is_not_the_expectation_warns(scene: Path, tmp_path: Path, caplog) -> None:
    views = stand_in_views(scene)
    views[0] = dataclasses.replace(views[0], depth=views[0].depth + 3.0)
    with caplog.at_level("WARNING", logger="ramvsnet"):
        write_run(tmp_path / "run", views, model_name="standin")
    assert any("view 0: depth differs" in r.getMessage() for r in caplog.records)


def test_torch_tensors_and_plane_vectors_are_accepted(scene: Path, tmp_path: Path) -> None:
    import torch

    views = stand_in_views(scene)
    v = views[0]
    stage0 = ForeignStage(prob=torch.from_numpy(v.stages[0].prob), hypotheses=torch.from_numpy(
        v.stages[0].hypotheses[:, 0, 0].copy()))
    views[0] = dataclasses.replace(v, depth=torch.from_numpy(v.depth), image=torch.from_numpy(v.image).permute(2, 0, 1),
                                   stages=[stage0, *v.stages[1:]])
    run = write_run(tmp_path / "run", views, model_name="standin")
    np.testing.assert_array_equal(run.read_volumes(0)[0].hypotheses, v.stages[0].hypotheses)
    np.testing.assert_array_equal(read_image(run.image_path(0)), v.image)
