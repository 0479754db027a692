"""θ diagnostics of the workbench: the sweep of AbsRel per region against θ (state and live plot), and the outliers
coloured by whether θ-fusion moved them closer to or farther from GT than θ = 1."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.evaluation.depth_metrics import depth_metrics
from ramvsnet.regions import PRECEDENCE, exclusive_masks
from tests.workbench.test_viewer_state import make_run, skewed
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.plots import move_theta_marker, theta_sweep_figure
from workbench.viewer.run_data import RunData, load_run_data
from workbench.viewer.state import (
    CLOSER_COLOR,
    FARTHER_COLOR,
    THETA_GRID,
    WINDOW_MISS_COLOR,
    ColorMode,
    RunViewer,
    colorize,
    theta_effect,
)


def with_region_masks(data: RunData) -> RunData:
    """The run with made-up, overlapping region masks (the plane scene's are empty): textureless left half,
    boundary a band of rows that crosses it (boundary wins there)."""
    views = []
    for view in data.views:
        h, w = view.size
        textureless = np.zeros((h, w), bool)
        textureless[:, : w // 2] = True
        boundary = np.zeros((h, w), bool)
        boundary[h // 3: h // 2] = True
        views.append(dataclasses.replace(view, textureless=textureless, boundary=boundary))
    return dataclasses.replace(data, views=views)


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run(tmp_path_factory.mktemp("diagnostics"))


@pytest.fixture(scope="module")
def viewer(run_path: Path) -> RunViewer:
    return RunViewer(with_region_masks(skewed(load_run_data(run_path))))


def test_theta_grid_spans_005_to_1() -> None:
    assert THETA_GRID[0] == 0.05 and THETA_GRID[-1] == 1.0 and len(THETA_GRID) == 20
    assert np.allclose(np.diff(THETA_GRID), 0.05)


def test_sweep_is_abs_rel_of_the_viewers_own_refusion_per_region(viewer: RunViewer) -> None:
    sweep = viewer.theta_sweep(0)
    assert list(sweep.abs_rel) == ["all"] + [r.name for r in PRECEDENCE]
    view = viewer.view(0)
    masks = exclusive_masks(view.textureless, view.boundary)
    for index, theta in enumerate(THETA_GRID):
        depth = viewer.depth(0, 3, theta)  # the viewer's θ-fusion (the slider's), no other θ rule
        assert sweep.abs_rel["all"][index] == pytest.approx(depth_metrics(depth, view.gt_depth).abs_rel)
        for name, mask in masks.items():
            assert sweep.abs_rel[name][index] == pytest.approx(depth_metrics(depth, view.gt_depth, mask).abs_rel)
    assert sweep.pixels["all"] == sum(sweep.pixels[r.name] for r in PRECEDENCE)
    assert min(sweep.pixels.values()) > 0
    assert np.ptp(sweep.abs_rel["all"]) > 0  # θ matters on the skewed volumes
    assert viewer.theta_sweep(0) is sweep  # cached per view
    at = viewer.abs_rel_of(0, viewer.depth(0, 3, 0.1))
    assert at["all"] == pytest.approx(sweep.abs_rel["all"][1])


def test_sweep_has_an_occluded_line_where_a_source_hides_pixels(viewer: RunViewer) -> None:
    data = viewer.data
    view = data.views[0]
    hidden = np.zeros(view.size, np.int16)
    hidden[:, : view.size[1] // 3] = 1  # as if a source view could not see the left third
    occluded = RunViewer(dataclasses.replace(data, occlusion_of=lambda view_id: (hidden, 2) if view_id == 0 else
                                             (None, 0)))
    sweep = occluded.theta_sweep(0)
    assert list(sweep.abs_rel) == ["all"] + [r.name for r in PRECEDENCE] + ["occluded"]
    depth = occluded.depth(0, 3, THETA_GRID[2])
    assert sweep.abs_rel["occluded"][2] == pytest.approx(depth_metrics(depth, view.gt_depth, hidden > 0).abs_rel)
    assert sweep.pixels["occluded"] == int((hidden > 0).sum())
    lines = {trace.name: trace for trace in theta_sweep_figure(sweep, 0.3, None).data}
    assert lines[f"occluded ({sweep.pixels['occluded']} px)"].line.color == "rgb(190, 60, 220)"


def test_sweep_needs_gt_and_distance(run_path: Path) -> None:
    data = load_run_data(run_path)
    no_gt = dataclasses.replace(data, views=[dataclasses.replace(v, gt_depth=None) for v in data.views])
    assert RunViewer(no_gt).theta_sweep(0) is None
    cas = RunViewer(load_run_data(make_run(run_path.parent, model="casmvsnet")))
    assert cas.theta_sweep(0) is None
    assert theta_sweep_figure(None, 0.1, None).data == ()


def test_figure_has_a_line_per_region_and_a_marker_at_theta(viewer: RunViewer) -> None:
    sweep = viewer.theta_sweep(0)
    at = viewer.abs_rel_of(0, viewer.depth(0, 3, 0.3))
    fig = theta_sweep_figure(sweep, 0.3, at)
    lines = [t for t in fig.data if not t.name.startswith("at θ")]
    markers = {t.name.removeprefix("at θ: "): t for t in fig.data if t.name.startswith("at θ")}
    assert len(lines) == 4 and set(markers) == set(sweep.abs_rel)
    np.testing.assert_allclose(lines[0].y, sweep.abs_rel["all"])
    assert markers["all"].x == (0.3,) and markers["all"].y == (pytest.approx(at["all"]),)
    assert fig.layout.shapes[0].x0 == 0.3
    move_theta_marker(fig, 0.7, {"all": 0.5})
    assert markers["all"].x == (0.7,) and markers["all"].y == (0.5,) and fig.layout.shapes[0].x1 == 0.7
    assert "θ = 0.70" in fig.layout.title.text


def test_theta_effect_signs_and_outlier_colours() -> None:
    gt = np.full((2, 3), 10.0, np.float32)
    error = np.array([[1.0, 3.0, 2.0], [np.nan, 5.0, 0.5]], np.float32)
    at_one = np.array([[2.0, 1.0, 2.0], [1.0, np.nan, 0.5]], np.float32)
    effect = theta_effect(error, at_one, gt)
    np.testing.assert_array_equal(effect, [[-1, 1, 0], [0, 0, 0]])
    assert theta_effect(error, at_one, None) is None
    pixels = np.arange(6)
    image = np.zeros((2, 3, 3), np.uint8)
    colors = colorize(ColorMode.RGB, pixels, image, np.ones((2, 3)), error, np.zeros((2, 3), np.uint8),
                      outlier_threshold=0.8, effect=effect)
    np.testing.assert_array_equal(colors[0], CLOSER_COLOR)
    np.testing.assert_array_equal(colors[1], FARTHER_COLOR)
    np.testing.assert_array_equal(colors[2], [255, 0, 40])  # an unchanged outlier stays red
    np.testing.assert_array_equal(colors[5], [0, 0, 0])  # not an outlier: its own colour


def test_viewer_theta_effect_compares_with_theta_one(viewer: RunViewer) -> None:
    depth = viewer.depth(0, 3, 0.1)
    effect = viewer.theta_effect(0, 3, depth)
    gt = viewer.view(0).gt_depth
    error, at_one = np.abs(depth - gt), np.abs(viewer.depth(0, 3, 1.0) - gt)
    np.testing.assert_array_equal(effect == -1, error < at_one - 1e-6 * gt)
    np.testing.assert_array_equal(effect == 1, error > at_one + 1e-6 * gt)
    assert (effect == -1).any() and (effect == 1).any()
    assert not viewer.theta_effect(0, 3, viewer.depth(0, 3, 1.0)).any()  # θ = 1 against itself: no change


@pytest.fixture(scope="module")
def app(run_path: Path) -> Iterator[WorkbenchApp]:
    workbench = WorkbenchApp([RunViewer(with_region_masks(skewed(load_run_data(run_path))))], port=0)
    yield workbench
    workbench.stop()


def test_live_plot_follows_view_and_theta(app: WorkbenchApp) -> None:
    app.set_view(0)
    assert app.wait_for_diagnostics(60.0)
    app.set_theta(0.25)
    fig = app.theta_plot.figure
    marker = next(t for t in fig.data if t.name == "at θ: boundary")
    depth = app.viewer.depth(0, 3, 0.25)
    assert marker.x == (0.25,)
    assert marker.y[0] == pytest.approx(app.viewer.abs_rel_of(0, depth)["boundary"])
    assert "view 0" in fig.layout.title.text and "θ = 0.25" in fig.layout.title.text
    assert "lowest AbsRel" in app.diagnostics_md.content
    app.set_view(1)
    assert app.wait_for_diagnostics(60.0)
    assert "view 1" in app.theta_plot.figure.layout.title.text
    line = next(t for t in app.theta_plot.figure.data if t.name.startswith("all"))
    np.testing.assert_allclose(line.y, app.viewer.theta_sweep(1).abs_rel["all"])


def test_outliers_by_theta_colour_the_current_points(app: WorkbenchApp) -> None:
    app.set_view(0)
    app.set_theta(0.1)
    app.set_outlier_threshold(0.0)  # every point with GT is an outlier
    try:
        app.set_outliers_by_theta(True)
        viewer = app.viewer
        depth = viewer.depth(0, 3, 0.1)
        effect = viewer.theta_effect(0, 3, depth)
        cloud = viewer.cloud(0, 3, depth, 0.0, app.settings.color, 0.0, effect=effect)
        closer = (cloud.colors == CLOSER_COLOR).all(1)
        farther = (cloud.colors == FARTHER_COLOR).all(1)
        np.testing.assert_array_equal(closer, effect.reshape(-1)[cloud.pixels] < 0)
        np.testing.assert_array_equal(farther, effect.reshape(-1)[cloud.pixels] > 0)
        assert f"**{int((effect < 0).sum()):,} closer**" in app.stats_md.content
        assert f"**{int((effect > 0).sum()):,} farther**" in app.stats_md.content
    finally:
        app.set_outliers_by_theta(False)
        app.set_outlier_threshold(app._default_outlier_threshold())
    assert "closer" not in app.stats_md.content


def test_window_mode_and_line(app: WorkbenchApp) -> None:
    app.set_view(1)
    app.set_theta(0.2)
    depth = app.viewer.depth(1, 3, 0.2)
    stats = app.viewer.window_stats(1, depth)
    assert stats is not None
    line = next(row for row in app.stats_md.content.splitlines() if row.startswith("GT inside each stage's window"))
    for st in stats:
        assert f"stage {st.stage}: {100 * st.gt_in_window:.1f} % in" in line
    app.set_color(ColorMode.WINDOW)
    try:
        assert app.settings.color is ColorMode.WINDOW
        cloud = app.viewer.cloud(1, 3, depth, 0.0, ColorMode.WINDOW, None)
        missed = app.viewer.window_missed(1, 3)
        np.testing.assert_array_equal((cloud.colors == WINDOW_MISS_COLOR).all(1), missed.reshape(-1)[cloud.pixels])
    finally:
        app.set_color(ColorMode.RGB)


def test_a_sweep_that_finishes_after_stop_draws_nothing(run_path: Path) -> None:
    """stop() does not wait for a running θ sweep; when the sweep ends afterwards it files its result and leaves
    the GUI alone (viser would queue an update on a stopped server and warn)."""
    workbench = WorkbenchApp([RunViewer(with_region_masks(skewed(load_run_data(run_path))))], port=0)
    assert workbench.wait_for_diagnostics(60.0)  # the sweep the first view started is drawn
    computed = dataclasses.replace(workbench.viewer.theta_sweep(0))  # a new object, to see it filed
    release, started = threading.Event(), threading.Event()

    def slow_job():
        started.set()
        release.wait(30.0)
        return computed

    key = (workbench.settings.run, workbench.settings.view)
    workbench.diagnostics_md.content = "before stop"
    job = workbench._worker.submit(workbench._sweep_worker, key, slow_job)
    assert started.wait(30.0)
    workbench.stop()
    release.set()
    job.result(60.0)
    assert workbench.diagnostics_md.content == "before stop"  # not redrawn
    assert workbench.viewer.cached_theta_sweep(0)[1] is computed  # but filed
