"""The live Viser workbench: GUI wiring around :class:`workbench.viewer.state.RunViewer` (no numerics here).

Scene: every view's camera frustum with its image (the current one highlighted), the current view's θ-fused points
(``/cloud/current``, rebuilt on every θ, confidence, stage or colour change), the other views' points from
``depth/`` (``/cloud/others``), ``points.ply`` and ``mesh.ply`` on toggles. Clicking the current view's image plane
picks a pixel and plots P and S over every stage's hypotheses at it.

Handlers are public methods (:meth:`WorkbenchApp.set_theta`, :meth:`WorkbenchApp.click`, ...) so tests and
benchmarks drive the same code the GUI does; GUI callbacks only call them. All state changes hold one lock:
viser runs callbacks of several clients concurrently.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.pointcloud.ply import load_ply
from workbench.network import check_port_free, url_host
from workbench.viewer.picking import pixel_from_click
from workbench.viewer.plots import curves_figure, slice_figure
from workbench.viewer.state import ColorMode, RunViewer, ViewCloud, image_of, subsample_pixels

__all__ = ["Settings", "WorkbenchApp", "check_port_free"]  # check_port_free: re-exported

_MAX_FRUSTUM_IMAGE_PX = 320


@dataclass
class Settings:
    """What the GUI controls, in one place (the source of truth the handlers read)."""

    run: int = 0
    view: int = 0
    stage: int = 3
    theta: float = 0.1
    min_confidence: float = 0.0
    color: ColorMode = ColorMode.RGB
    max_points: int = 1_000_000
    outlier_threshold: float = 1.0
    show_others: bool = True
    show_mesh: bool = False
    show_ply: bool = False
    plane: int = 0
    slice_axis: str = "row"
    slice_index: int = 0
    pixel: tuple[float, float] = (0.0, 0.0)
    point_count: int = field(default=0)


def _downsample(cloud: ViewCloud, view_id: int, fraction: float) -> ViewCloud:
    """Keep about ``fraction`` of the points, the same ones every time (:func:`subsample_pixels`)."""
    if fraction >= 1.0:
        return cloud
    keep = subsample_pixels(cloud.pixels, view_id, fraction)
    return ViewCloud(cloud.points[keep], cloud.colors[keep], cloud.pixels[keep])


def _small(image: np.ndarray) -> np.ndarray:
    step = max(1, int(np.ceil(max(image.shape[:2]) / _MAX_FRUSTUM_IMAGE_PX)))
    return np.ascontiguousarray(image[::step, ::step])


def _quaternion_wxyz(rotation: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(rotation).wxyz


class WorkbenchApp:
    """A running workbench.

    Args:
        runs: the runs to switch between (A, then B of ``--compare``); they must share view ids.
        host: address to listen on (127.0.0.1 unless the user shares it).
        port: port; 0 picks a free one (tests).
        verbose: let viser print connection messages.

    Raises:
        InputError: the port is in use, or the runs have no view in common.
    """

    def __init__(self, runs: list[RunViewer], host: str = "127.0.0.1", port: int = 8080,
                 verbose: bool = False) -> None:
        import viser

        if not runs:
            raise ValueError("at least one run")
        common = set(runs[0].view_ids).intersection(*(r.view_ids for r in runs[1:]))
        if not common:
            raise InputError("--compare", "", "the two runs have no reference view in common")
        self.runs = runs
        self.view_ids = [v for v in runs[0].view_ids if v in common]
        self.lock = threading.RLock()
        first = runs[0]
        self.settings = Settings(view=self.view_ids[0], stage=first.num_stages(self.view_ids[0]),
                                 theta=first.data.theta)
        self.settings.outlier_threshold = self._default_outlier_threshold()
        h, w = first.view(self.view_ids[0]).size
        self.settings.pixel = ((w - 1) / 2.0, (h - 1) / 2.0)
        check_port_free(host, port)
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        if port != 0 and self.server.get_port() != port:
            self.server.stop()
            raise InputError("--port", str(port), f"{host}:{port} is in use; pick another port with --port")
        self.host = host
        self.timings_ms: dict[str, float] = {}
        try:
            self._build_scene_static()
            self._build_gui()
            self._refresh_all()
        except BaseException:  # e.g. an unreadable volumes file: no server left listening behind the error
            self.server.stop()
            raise

    # ------------------------------------------------------------------------------------------------ properties

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{url_host(self.host)}:{self.port}"

    @property
    def viewer(self) -> RunViewer:
        return self.runs[self.settings.run]

    def _default_outlier_threshold(self) -> float:
        """Two hypothesis spacings of the last stage at the first view's centre (scene units)."""
        viewer = self.runs[0]
        last = viewer.stages(self.view_ids[0])[-1]
        _, h, w = last.shape
        column = last.hypotheses[:, h // 2, w // 2].numpy()
        spacing = float(np.median(np.diff(column))) if column.size > 1 else 1.0
        return round(max(2.0 * spacing, 1e-3), 3)

    # ------------------------------------------------------------------------------------------------ building

    def _build_scene_static(self) -> None:
        scene = self.server.scene
        viewer = self.runs[0]
        centers = np.stack([viewer.view(v).center for v in self.view_ids])
        ups = np.stack([-viewer.view(v).extrinsic[1, :3] for v in self.view_ids])
        up = ups.mean(0)
        up = up / max(np.linalg.norm(up), 1e-9)
        scene.set_up_direction(tuple(float(x) for x in up))
        view0 = viewer.view(self.view_ids[0])
        depth0 = float(np.median(view0.depth[view0.depth > 0])) if (view0.depth > 0).any() else 1.0
        look_at = view0.center + view0.extrinsic[2, :3] * depth0
        self.server.initial_camera.position = tuple(float(x) for x in centers.mean(0) - 0.3 * depth0
                                                    * view0.extrinsic[2, :3] + 0.2 * depth0 * up)
        self.server.initial_camera.look_at = tuple(float(x) for x in look_at)
        self.server.initial_camera.up = tuple(float(x) for x in up)
        self.server.initial_camera.near = 0.01 * depth0
        self.server.initial_camera.far = 100.0 * depth0
        self._frustums = {}
        for view_id in self.view_ids:
            plane = viewer.frustum(view_id)
            self._frustums[view_id] = scene.add_camera_frustum(
                f"/frustums/view_{view_id:08d}", fov=plane.fov, aspect=plane.aspect, scale=viewer.frustum_scale,
                thickness=0.01 * viewer.frustum_scale, image=_small(viewer.view(view_id).image), format="jpeg",
                wxyz=_quaternion_wxyz(plane.rotation), position=tuple(float(x) for x in plane.position),
                color=(120, 120, 120))
            self._frustums[view_id].on_click(lambda event, v=view_id: self._frustum_clicked(v, event))
        self._mesh_handle = None
        self._ply_handle = None
        self.server.scene.on_click()(self._scene_clicked)

    def _build_gui(self) -> None:
        gui = self.server.gui
        s = self.settings
        with gui.add_folder("Run and view"):
            if len(self.runs) > 1:
                self.run_dropdown = gui.add_dropdown("run (A/B)", [f"{'AB'[i]}: {r.data.name}" for i, r
                                                                   in enumerate(self.runs)])
                self.run_dropdown.on_update(lambda _: self.set_run(self.run_dropdown.options.index(
                    self.run_dropdown.value)))
            self.view_dropdown = gui.add_dropdown("view", [str(v) for v in self.view_ids], initial_value=str(s.view))
            self.view_dropdown.on_update(lambda _: self._changed("view", int(self.view_dropdown.value), self.set_view))
            stages = [str(i) for i in range(1, self.viewer.num_stages(s.view) + 1)]
            self.stage_dropdown = gui.add_dropdown("stage", stages, initial_value=str(s.stage))
            self.stage_dropdown.on_update(lambda _: self._changed("stage", int(self.stage_dropdown.value),
                                                                  self.set_stage))
            self.info_md = gui.add_markdown("")
        with gui.add_folder("Fusion and points"):
            self.theta_slider = gui.add_slider("θ (|S| ≤ θ)", min=0.01, max=1.0, step=0.01,
                                               initial_value=float(np.clip(round(s.theta, 2), 0.01, 1.0)))
            self.theta_slider.on_update(lambda _: self._changed("theta", self.theta_slider.value, self.set_theta))
            self.theta_note = gui.add_markdown("")
            self.conf_slider = gui.add_slider("min confidence", min=0.0, max=1.0, step=0.01, initial_value=0.0)
            self.conf_slider.on_update(lambda _: self.set_min_confidence(self.conf_slider.value))
            self.color_dropdown = gui.add_dropdown("colour", [m.value for m in ColorMode], initial_value="rgb")
            self.color_dropdown.on_update(lambda _: self.set_color(ColorMode(self.color_dropdown.value)))
            self.max_points_slider = gui.add_slider("max points (downsampling)", min=10_000, max=4_000_000,
                                                    step=10_000, initial_value=s.max_points)
            self.max_points_slider.on_update(lambda _: self.set_max_points(int(self.max_points_slider.value)))
            self.outlier_number = gui.add_number("outlier error >", initial_value=s.outlier_threshold, min=0.0,
                                                 step=0.001)
            self.outlier_number.on_update(lambda _: self.set_outlier_threshold(float(self.outlier_number.value)))
            self.others_checkbox = gui.add_checkbox("other views' points", initial_value=True)
            self.others_checkbox.on_update(lambda _: self.set_show_others(self.others_checkbox.value))
            self.mesh_checkbox = gui.add_checkbox("mesh.ply", initial_value=False)
            self.mesh_checkbox.on_update(lambda _: self.set_show_mesh(self.mesh_checkbox.value))
            self.ply_checkbox = gui.add_checkbox("points.ply", initial_value=False)
            self.ply_checkbox.on_update(lambda _: self.set_show_ply(self.ply_checkbox.value))
            self.count_md = gui.add_markdown("")
            self.depth_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="depth (θ-fused)")
            self.kept_image = gui.add_image(np.zeros((8, 8, 3), np.uint8),
                                            label="kept probability mass at θ (0..1)")
            self.stats_md = gui.add_markdown("")
        with gui.add_folder("Pixel (click the highlighted image)"):
            self.pixel_md = gui.add_markdown("")
            self.curves_plot = gui.add_plotly(curves_figure([], None, s.theta), aspect=1.2)
        with gui.add_folder("Hypothesis planes", expand_by_default=False):
            self.plane_slider = gui.add_slider("plane", min=0, max=1, step=1, initial_value=0)
            self.plane_slider.on_update(lambda _: self._changed("plane", int(self.plane_slider.value), self.set_plane))
            self.plane_p_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="P of the plane")
            self.plane_s_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="S of the plane (−1..1)")
        with gui.add_folder("Distance slices", expand_by_default=False):
            self.slice_axis_dropdown = gui.add_dropdown("along", ["row", "column"], initial_value="row")
            self.slice_axis_dropdown.on_update(lambda _: self._changed(
                "slice_axis", self.slice_axis_dropdown.value, lambda a: self.set_slice(a, self.settings.slice_index)))
            self.slice_slider = gui.add_slider("index", min=0, max=1, step=1, initial_value=0)
            self.slice_slider.on_update(lambda _: self._changed(
                "slice_index", int(self.slice_slider.value), lambda i: self.set_slice(self.settings.slice_axis, i)))
            self.slice_plot = gui.add_plotly(slice_figure_placeholder(), aspect=1.2)

    # ------------------------------------------------------------------------------------------------ handlers

    def _changed(self, name: str, value, handler) -> None:
        """GUI callback: call ``handler(value)`` only when the value differs from :attr:`settings` (handlers set
        the settings first and then the widgets, so widget echoes do not recompute twice)."""
        current = getattr(self.settings, name)
        if isinstance(value, float) and isinstance(current, float) and abs(value - current) < 1e-9:
            return
        if value != current:
            handler(value)

    def set_theta(self, theta: float) -> None:
        """Re-fuse the current view with ``theta`` and push its depth image, points and point count."""
        with self.lock:
            self.settings.theta = float(theta)
            if self.theta_slider.value != round(theta, 2):
                self.theta_slider.value = float(np.clip(round(theta, 2), 0.01, 1.0))
            self._refresh_current()
            self._refresh_curves()
            self._refresh_slice()

    def set_view(self, view_id: int) -> None:
        with self.lock:
            if view_id not in self.view_ids:
                raise ValueError(f"view {view_id} is not in the run")
            self.settings.view = view_id
            h, w = self.viewer.view(view_id).size
            self.settings.pixel = ((w - 1) / 2.0, (h - 1) / 2.0)
            self._refresh_all()

    def set_stage(self, stage: int) -> None:
        with self.lock:
            self.settings.stage = stage
            self._refresh_all()

    def set_run(self, index: int) -> None:
        with self.lock:
            self.settings.run = index
            stages = self.viewer.num_stages(self.settings.view)
            self.settings.stage = min(self.settings.stage, stages)
            self._refresh_all()

    def set_min_confidence(self, value: float) -> None:
        with self.lock:
            self.settings.min_confidence = float(value)
            self._refresh_current()
            self._refresh_others()

    def set_color(self, mode: ColorMode) -> None:
        with self.lock:
            self.settings.color = mode
            self._refresh_current()
            self._refresh_others()

    def set_max_points(self, value: int) -> None:
        with self.lock:
            self.settings.max_points = int(value)
            self._refresh_current()
            self._refresh_others()

    def set_outlier_threshold(self, value: float) -> None:
        with self.lock:
            self.settings.outlier_threshold = float(value)
            self._refresh_current()
            self._refresh_others()

    def set_show_others(self, value: bool) -> None:
        with self.lock:
            self.settings.show_others = bool(value)
            self._refresh_others()

    def set_show_mesh(self, value: bool) -> None:
        with self.lock:
            self.settings.show_mesh = bool(value)
            self._refresh_extras()

    def set_show_ply(self, value: bool) -> None:
        with self.lock:
            self.settings.show_ply = bool(value)
            self._refresh_extras()

    def set_plane(self, index: int) -> None:
        with self.lock:
            self.settings.plane = int(index)
            self._refresh_plane()

    def set_slice(self, axis: str, index: int) -> None:
        with self.lock:
            self.settings.slice_axis = axis
            self.settings.slice_index = int(index)
            self._refresh_slice()

    def pick_pixel(self, u: float, v: float) -> None:
        """Show the curves of full-resolution pixel (u, v) of the current view."""
        with self.lock:
            self.settings.pixel = (float(u), float(v))
            self._refresh_curves()

    def click(self, ray_origin: np.ndarray, ray_direction: np.ndarray) -> tuple[float, float] | None:
        """A scene click: intersect the ray with the current view's image plane; pick that pixel if it hits."""
        with self.lock:
            hit = pixel_from_click(np.asarray(ray_origin), np.asarray(ray_direction),
                                   self.viewer.frustum(self.settings.view))
            if hit is not None:
                self.pick_pixel(*hit)
            return hit

    def _scene_clicked(self, event) -> None:  # viser SceneClickEvent
        self.click(np.array(event.ray_origin), np.array(event.ray_direction))

    def _frustum_clicked(self, view_id: int, event) -> None:  # viser SceneNodePointerEvent
        if view_id != self.settings.view:
            self.view_dropdown.value = str(view_id)  # selecting a frustum makes it current
            return
        self.click(np.array(event.ray_origin), np.array(event.ray_direction))

    def stop(self) -> None:
        self.server.stop()

    # ------------------------------------------------------------------------------------------------ refreshes

    def _refresh_all(self) -> None:
        s = self.settings
        viewer = self.viewer
        d, h, w = viewer.stages(s.view)[s.stage - 1].shape
        for view_id, frustum in self._frustums.items():
            frustum.color = (255, 60, 0) if view_id == s.view else (120, 120, 120)
        self.stage_dropdown.options = tuple(str(i) for i in range(1, viewer.num_stages(s.view) + 1))
        self.stage_dropdown.value = str(s.stage)
        self.plane_slider.max = d - 1
        s.plane = min(s.plane, d - 1)
        self.plane_slider.value = s.plane
        limit = h - 1 if s.slice_axis == "row" else w - 1
        self.slice_slider.max = limit
        s.slice_index = min(s.slice_index, limit) if s.slice_index else limit // 2
        self.slice_slider.value = s.slice_index
        has_gt = viewer.view(s.view).gt_depth is not None
        has_distance = viewer.has_distance(s.view)
        theta_text = f"θ of the run {viewer.data.theta:g}" if has_distance else "no distance volumes"
        self.info_md.content = (f"**{viewer.data.name}**, {theta_text}; stage {s.stage}: {d} planes at {h}×{w}"
                                + ("" if has_gt else f"  \n_{viewer.data.gt_note or 'no GT depth'}_"))
        # Without distance volumes θ selects nothing (depth is the expectation over all planes): say so, and
        # offer neither the slider nor the S panels.
        self.theta_slider.disabled = not has_distance
        self.theta_note.content = "" if has_distance else ("_this run has no distance volumes: θ does not apply "
                                                           "(depth is the expectation over all planes)_")
        self.plane_s_image.visible = has_distance
        self.mesh_checkbox.disabled = viewer.data.mesh_path is None
        self.ply_checkbox.disabled = viewer.data.points_path is None
        self._refresh_current()
        self._refresh_others()
        self._refresh_extras()
        self._refresh_curves()
        self._refresh_plane()
        self._refresh_slice()

    def _fraction(self, current_count: int) -> float:
        total = current_count + (self._others_count() if self.settings.show_others else 0)
        return min(1.0, self.settings.max_points / max(total, 1))

    def _others_count(self) -> int:
        s = self.settings
        return int(sum(int(((self.viewer.view(v).depth > 0) & (self.viewer.view(v).confidence
                                                                >= s.min_confidence)).sum())
                       for v in self.view_ids if v != s.view))

    def _refresh_current(self) -> None:
        """The θ-dependent part: re-fuse, back-project, push points, depth image, count and statistics."""
        s = self.settings
        viewer = self.viewer
        start = time.perf_counter()
        depth = viewer.depth(s.view, s.stage, s.theta)
        fused = time.perf_counter()
        cloud = viewer.cloud(s.view, s.stage, depth, s.min_confidence, s.color, s.outlier_threshold)
        cloud = _downsample(cloud, s.view, self._fraction(cloud.points.shape[0]))
        self.server.scene.add_point_cloud("/cloud/current", cloud.points, cloud.colors,
                                          point_size=0.5 * viewer.frustum_scale / max(depth.shape) * 8,
                                          precision="float32", point_shape="square", point_shading="flat")
        self.server.flush()
        pushed = time.perf_counter()
        self.timings_ms = {"refuse_ms": 1e3 * (fused - start), "points_ms": 1e3 * (pushed - fused)}
        s.point_count = int(cloud.points.shape[0])
        theta_text = f"θ = {s.theta:.2f}" if viewer.has_distance(s.view) else "no θ: expectation"
        pixels = int(depth.size)
        with_depth = int((depth > 0).sum())
        kept = viewer.kept_mass(s.view, s.stage, s.theta)
        low = "" if kept is None else f"; kept mass < 1 % at {100 * float((kept < 0.01).mean()):.1f} % of pixels"
        self.count_md.content = (f"current view {s.view}: **{s.point_count:,} points** shown; {with_depth:,} of "
                                 f"{pixels:,} pixels have depth ({theta_text}{low})")
        self.kept_image.visible = kept is not None
        if kept is not None:
            self.kept_image.image = image_of(kept, 0.0, 1.0)
        valid = depth[depth > 0]
        lo, hi = (float(valid.min()), float(valid.max())) if valid.size else (0.0, 1.0)
        self.depth_image.image = image_of(np.where(depth > 0, depth, np.nan), lo, hi)
        self._refresh_stats(depth)

    def _refresh_stats(self, depth: np.ndarray) -> None:
        s = self.settings
        viewer = self.viewer
        if s.stage != viewer.num_stages(s.view):
            depth = viewer.depth(s.view, viewer.num_stages(s.view), s.theta)
        stats = viewer.region_stats(s.view, depth, s.outlier_threshold)
        if stats is None:
            self.stats_md.content = "_no GT depth: no error statistics_"
            return
        rows = ["| region | pixels | mean err | median | outliers |", "|---|---|---|---|---|"]
        for st in stats:
            if st.pixels:
                rows.append(f"| {st.region} | {st.pixels} | {st.mean_error:.3g} | {st.median_error:.3g} | "
                            f"{100 * st.outlier_fraction:.1f}% |")
            else:
                rows.append(f"| {st.region} | 0 | – | – | – |")
        self.stats_md.content = "\n".join(rows)

    def _refresh_others(self) -> None:
        s = self.settings
        viewer = self.viewer
        if not s.show_others or len(self.view_ids) < 2:
            self.server.scene.add_point_cloud("/cloud/others", np.zeros((0, 3), np.float32),
                                              np.zeros((0, 3), np.uint8), visible=False)
            return
        fraction = self._fraction(int(self.settings.point_count))
        # A loop over views, each vectorised; the points are thinned before back-projection and colouring.
        clouds = [viewer.stored_cloud(v, s.min_confidence, s.color, s.outlier_threshold, fraction)
                  for v in self.view_ids if v != s.view]
        points = np.concatenate([c.points for c in clouds]) if clouds else np.zeros((0, 3), np.float32)
        colors = np.concatenate([c.colors for c in clouds]) if clouds else np.zeros((0, 3), np.uint8)
        size = viewer.view(s.view).size
        self.server.scene.add_point_cloud("/cloud/others", points, colors,
                                          point_size=0.5 * viewer.frustum_scale / max(size) * 8,
                                          precision="float32", point_shape="square", point_shading="flat")

    def _refresh_extras(self) -> None:
        s = self.settings
        data = self.viewer.data
        if self._mesh_handle is not None:
            self._mesh_handle.remove()
            self._mesh_handle = None
        if self._ply_handle is not None:
            self._ply_handle.remove()
            self._ply_handle = None
        if s.show_mesh and data.mesh_path is not None:
            self._mesh_handle = self.server.scene.add_mesh_trimesh("/mesh", load_ply(data.mesh_path))
        if s.show_ply and data.points_path is not None:
            cloud = load_ply(data.points_path)
            colors = getattr(cloud, "colors", None)
            colors = np.asarray(colors)[:, :3] if colors is not None and len(colors) else (200, 200, 200)
            points = np.asarray(cloud.vertices, dtype=np.float32)
            self._ply_handle = self.server.scene.add_point_cloud(
                "/points_ply", points, colors, precision="float32", point_shape="square", point_shading="flat",
                point_size=0.5 * self.viewer.frustum_scale / 100)

    def _refresh_curves(self) -> None:
        s = self.settings
        viewer = self.viewer
        u, v = s.pixel
        curves = viewer.curves(s.view, u, v, s.theta)
        gt = viewer.gt_at(s.view, u, v)
        self.curves_plot.figure = curves_figure(curves, gt, s.theta,
                                                f"view {s.view}, pixel ({u:.0f}, {v:.0f})")
        gt_text = f"{gt:.4g}" if gt is not None else "none"
        self.pixel_md.content = (f"pixel (u, v) = ({u:.1f}, {v:.1f}); predicted {curves[-1].depth:.4g}, "
                                 f"GT {gt_text}")
        self.last_curves = curves

    def _refresh_plane(self) -> None:
        s = self.settings
        prob, sdf = self.viewer.plane(s.view, s.stage, s.plane)
        self.plane_p_image.image = image_of(prob, 0.0, max(float(prob.max()), 1e-6))
        self.plane_s_image.image = image_of(sdf if sdf is not None else np.zeros_like(prob), -1.0, 1.0)

    def _refresh_slice(self) -> None:
        s = self.settings
        _, h, w = self.viewer.stages(s.view)[s.stage - 1].shape
        limit = h - 1 if s.slice_axis == "row" else w - 1
        if self.slice_slider.max != limit:
            self.slice_slider.max = limit
        index = min(s.slice_index, limit)
        volume_slice = self.viewer.volume_slice(s.view, s.stage, s.slice_axis, index, s.theta)
        self.slice_plot.figure = slice_figure(volume_slice, f"stage {s.stage}, {s.slice_axis} {index}")


def slice_figure_placeholder():
    import plotly.graph_objects as go

    return go.Figure()
