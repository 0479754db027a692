"""The workbench on large runs, at tiny sizes: opening reads only the shown view's volumes, every per-view cache
stays bounded, the other views' points need no ray grid, the point budget caps both clouds, and a dragged slider's
queued updates collapse to its latest value. Also the run folder ``bench/large_view.py`` builds."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

import ramvsnet.inference.run_folder as run_folder
from bench.large_view import build_run
from ramvsnet.inference.run_folder import RunFolder, stage_sizes
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.run_data import load_run_data
from workbench.viewer.state import ColorMode, RunViewer

VIEWS, HEIGHT, WIDTH = 5, 48, 64


@pytest.fixture(scope="module")
def run_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_run(tmp_path_factory.mktemp("large"), views=VIEWS, size=(HEIGHT, WIDTH))


def test_bench_run_is_a_run_folder_of_infer(run_path: Path) -> None:
    """The benchmark's run: the cascade's stage grids and planes, GT and regions, depth/ the run's θ-fusion."""
    data = load_run_data(run_path)
    viewer = RunViewer(data)
    assert data.view_ids == list(range(VIEWS)) and data.has_volumes and data.has_distance and not data.gt_note
    grids = stage_sizes((HEIGHT, WIDTH), 3)
    assert viewer.stage_shapes(0) == [(d, *grid) for d, grid in zip((64, 32, 8), grids)]
    view = viewer.view(1)
    assert view.gt_depth is not None and view.boundary.any() and view.textureless.any()
    np.testing.assert_allclose(viewer.depth(1, 3, data.theta), view.depth, rtol=1e-5)
    assert 0.0 <= view.confidence.min() and view.confidence.max() <= 1.0
    assert (RunFolder.open(run_path).kept_mass_path(1)).is_file()


def test_opening_reads_the_volumes_of_the_shown_view_only(run_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Loading checks every view's volume headers but reads no volume data; the app reads the first view's volumes
    once (its θ sweep included), and another view's only when it is shown."""
    read: list[str] = []
    original = run_folder.read_volumes

    def counting(path, *args, **kwargs):
        read.append(Path(path).name)
        return original(path, *args, **kwargs)

    monkeypatch.setattr(run_folder, "read_volumes", counting)
    data = load_run_data(run_path)
    assert read == [] and len(data.layouts) == VIEWS
    app = WorkbenchApp([RunViewer(data)], port=0)
    try:
        assert app.wait_for_diagnostics(60.0)
        assert read == ["00000000.npz"]
        app.set_color(ColorMode.ERROR)  # the other views' points again: stored depth maps only
        app.set_show_others(False)
        app.set_show_others(True)
        assert read == ["00000000.npz"]
        app.set_view(3)
        assert app.wait_for_diagnostics(60.0)
        assert read == ["00000000.npz", "00000003.npz"]
    finally:
        app.stop()


def test_volume_cache_is_bounded_by_views_and_bytes(run_path: Path) -> None:
    data = load_run_data(run_path)
    one_view = sum(s.nbytes for s in RunViewer(data).stages(0))
    viewer = RunViewer(data, cache_views=4, cache_bytes=int(2.5 * one_view))
    for view_id in range(VIEWS):
        viewer.stages(view_id)
        assert viewer.cached_volume_bytes <= viewer.cache_bytes
    assert viewer.cached_volume_views == [3, 4]  # least recently used first
    viewer.stages(3)
    viewer.stages(0)
    assert viewer.cached_volume_views == [3, 0]
    tight = RunViewer(data, cache_bytes=1)  # smaller than one view: the view in use stays
    for view_id in range(VIEWS):
        assert tight.stages(view_id) and tight.cached_volume_views == [view_id]
    few = RunViewer(data, cache_views=2)
    for view_id in range(VIEWS):
        few.stages(view_id)
    assert few.cached_volume_views == [3, 4]


def test_per_view_caches_stay_bounded_when_every_view_is_visited(run_path: Path) -> None:
    viewer = RunViewer(load_run_data(run_path))
    for view_id in range(VIEWS):
        for stage in (1, 2, 3):
            depth = viewer.depth(view_id, stage, 0.3)
            viewer.cloud(view_id, stage, depth, 0.0, ColorMode.RGB, 1.0)
            viewer.theta_effect(view_id, stage, depth)
        viewer.fusion_mask(view_id, viewer.view(view_id).depth, 0.5)
    assert len(viewer._rays) <= 6 and len(viewer._at_one) <= 6 and len(viewer._sources) <= 2
    assert len(viewer.cached_volume_views) <= viewer.cache_views


@pytest.mark.parametrize("mode", list(ColorMode))
@pytest.mark.parametrize("threshold", [None, 0.0, 2.0])
def test_other_views_points_need_no_ray_grid(run_path: Path, mode: ColorMode, threshold: float | None) -> None:
    """``stored_cloud`` back-projects along rays of the kept pixels alone and colours them from gathered values:
    the points of the cached-grid path, the same colours, no ray grid built."""
    viewer = RunViewer(load_run_data(run_path))
    for view_id in range(VIEWS):
        thin = viewer.stored_cloud(view_id, 0.2, mode, threshold, fraction=0.4)
        assert not viewer._rays
        grid = viewer.cloud(view_id, 3, viewer.view(view_id).depth, 0.2, mode, threshold, 0.4)
        viewer._rays.clear()
        np.testing.assert_array_equal(thin.pixels, grid.pixels)
        np.testing.assert_allclose(thin.points, grid.points, rtol=1e-6, atol=1e-4)
        np.testing.assert_array_equal(thin.colors, grid.colors)


def test_stage_pixels_index_full_resolution_maps(run_path: Path) -> None:
    """At a coarse stage the gathered colours are those of the stage maps (every stride-th pixel)."""
    viewer = RunViewer(load_run_data(run_path))
    depth = viewer.depth(2, 1, 0.5)
    grid = viewer.cloud(2, 1, depth, 0.0, ColorMode.REGION, 1.0)
    rays = viewer.cloud(2, 1, depth, 0.0, ColorMode.REGION, 1.0, grid_rays=False)
    np.testing.assert_allclose(rays.points, grid.points, rtol=1e-6, atol=1e-4)
    np.testing.assert_array_equal(rays.colors, grid.colors)
    image = viewer.stage_map(2, 1, viewer.view(2).image).reshape(-1, 3)
    rgb = viewer.cloud(2, 1, depth, 0.0, ColorMode.RGB, None, grid_rays=False)
    np.testing.assert_array_equal(rgb.colors, image[rgb.pixels])


def test_point_budget_caps_both_clouds_together(tmp_path: Path) -> None:
    """The current view and the other views are thinned by one fraction of all their points, so the points
    shown add up to the budget (before, the other views' share was computed from the already thinned current
    view and overshot)."""
    data = load_run_data(build_run(tmp_path, views=VIEWS, size=(96, 128)))
    app = WorkbenchApp([RunViewer(data)], port=0)
    try:
        app.set_max_points(12_000)
        others = app.server.scene._handle_from_node_name["/cloud/others"]
        total = app.settings.point_count + len(others.points)
        assert abs(total - 12_000) < 0.04 * 12_000, total
        assert app.wait_for_diagnostics(60.0)
    finally:
        app.stop()


def test_queued_slider_updates_collapse_to_the_latest_value(run_path: Path) -> None:
    """While one update holds the lock, the callbacks viser queued for a dragged slider all read its value once
    they get the lock: the handler runs once, for the last value."""
    app = WorkbenchApp([RunViewer(load_run_data(run_path))], port=0)
    calls: list[float] = []

    def handler(value: float) -> None:
        calls.append(value)
        app.settings.theta = value

    try:
        threads = []
        with app.lock:  # an update in progress
            for value in (0.21, 0.34, 0.47, 0.58):
                app.theta_slider._impl.value = value  # what viser does when the message arrives
                thread = threading.Thread(target=app._changed, args=("theta", lambda: app.theta_slider.value, handler))
                thread.start()
                threads.append(thread)
            time.sleep(0.2)
            assert calls == []
        for thread in threads:
            thread.join(10)
        assert calls == [0.58]
        assert app.wait_for_diagnostics(60.0)
    finally:
        app.stop()
