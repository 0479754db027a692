"""The live Viser workbench: GUI wiring around :class:`workbench.viewer.state.RunViewer` (no numerics here).

Scene: every view's camera frustum with its image (the current one highlighted), the current view's θ-fused points
(``/cloud/current``, rebuilt on every θ, confidence, stage or colour change), the other views' points from
``depth/`` (``/cloud/others``), ``points.ply`` and ``mesh.ply`` on toggles. Clicking the current view's image plane
picks a pixel and plots P and S over every stage's hypotheses at it. The "θ diagnostics" panel plots AbsRel per
region against θ for the current view (computed once per view on a worker thread, see :meth:`WorkbenchApp.
wait_for_diagnostics`), with a marker at the current θ. A run without volumes opens with the stored depth maps only:
the θ slider, the pixel curves, the planes, the slices and the diagnostics are off, and a note names the command
that adds the volumes.

Handlers are public methods (:meth:`WorkbenchApp.set_theta`, :meth:`WorkbenchApp.click`, ...) so tests and
benchmarks drive the same code the GUI does; GUI callbacks only call them. All state changes hold one lock:
viser runs callbacks of several clients concurrently.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.pointcloud.fusion import FusionConfig
from ramvsnet.pointcloud.ply import load_ply
from workbench.network import check_port_free, url_host
from workbench.viewer.picking import pixel_from_click
from workbench.viewer.plots import curves_figure, move_theta_marker, slice_figure, theta_sweep_figure
from workbench.viewer.state import ColorMode, RunViewer, image_of

__all__ = ["Settings", "WorkbenchApp", "check_port_free"]  # check_port_free: re-exported

_MAX_FRUSTUM_IMAGE_PX = 320
#: Frustum line width, as a fraction of the frustum size (``RunViewer.frustum_scale``).
FRUSTUM_LINE_FRACTION = 0.01
#: Side of one depth-map point in the 3D view, in frustum sizes per image pixel along the longer image side: at 4,
#: neighbouring points of a view touch when seen from near its camera.
POINT_SIZE_PER_PIXEL = 4.0
#: Side of one point of a fused ``points.ply``, as a fraction of the frustum size.
PLY_POINT_FRACTION = 0.005

#: "frustum images" choices: (size of the other views' frustums relative to the current one's, images drawn).
FRUSTUM_IMAGE_MODES: dict[str, tuple[float, bool]] = {"small": (0.3, True), "full": (1.0, True), "off": (1.0, False)}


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
    fused_count: int | None = None
    frustum_images: str = "small"
    outliers_by_theta: bool = False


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
        self._current_candidates = 0  # the current view's points that pass the filters, before the budget thins them
        # θ sweeps (several re-fusions of a view) run here, off the lock, so a view change is not held up by them.
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="theta-sweep")
        self._stopped = False  # set by stop(): a sweep finishing afterwards files its result but draws nothing
        self._sweep_jobs: dict[tuple[int, int], Future] = {}
        self._sweep_figures: dict[tuple[int, int], object] = {}  # (run, view) → its plotly figure, built once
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
        """Two hypothesis spacings of the last stage at the first view's centre (scene units); without volumes 1 %
        of the first view's median depth."""
        viewer = self.runs[0]
        if not viewer.has_volumes:
            depth = viewer.view(self.view_ids[0]).depth
            return round(max(0.01 * float(np.median(depth[depth > 0])) if (depth > 0).any() else 1.0, 1e-3), 3)
        last = viewer.stages(self.view_ids[0])[-1]
        _, h, w = last.shape
        column = last.hypotheses[:, h // 2, w // 2].numpy()
        spacing = float(np.median(np.diff(column))) if column.size > 1 else 1.0
        return round(max(2.0 * spacing, 1e-3), 3)

    # ------------------------------------------------------------------------------------------------ building

    def _build_scene_static(self) -> None:
        scene = self.server.scene
        viewer = self.runs[0]
        ups = np.stack([-viewer.view(v).extrinsic[1, :3] for v in self.view_ids])
        up = ups.mean(0)
        up = up / max(np.linalg.norm(up), 1e-9)
        scene.set_up_direction(tuple(float(x) for x in up))
        # Open looking through the first reference camera (its own frustum carries no image: nothing hides the
        # points it studies), with its vertical field of view.
        view0 = viewer.view(self.view_ids[0])
        depth0 = float(np.median(view0.depth[view0.depth > 0])) if (view0.depth > 0).any() else 1.0
        forward, down = view0.extrinsic[2, :3], view0.extrinsic[1, :3]
        self.server.initial_camera.position = tuple(float(x) for x in view0.center)
        self.server.initial_camera.look_at = tuple(float(x) for x in view0.center + forward * depth0)
        self.server.initial_camera.up = tuple(float(x) for x in -down)
        self.server.initial_camera.fov = float(viewer.frustum(self.view_ids[0]).fov)
        self.server.initial_camera.near = 0.01 * depth0
        self.server.initial_camera.far = 100.0 * depth0
        self._frustums = {}
        self._frustum_state: dict[int, tuple[float, bool]] = {}
        self._refresh_frustums()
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
            self.view_dropdown.on_update(lambda _: self._changed("view", lambda: int(self.view_dropdown.value),
                                                                 self.set_view))
            stages = [str(i) for i in range(1, self.viewer.num_stages(s.view) + 1)]
            self.stage_dropdown = gui.add_dropdown("stage", stages, initial_value=str(s.stage))
            self.stage_dropdown.on_update(lambda _: self._changed("stage", lambda: int(self.stage_dropdown.value),
                                                                  self.set_stage))
            self.info_md = gui.add_markdown("")
            self.volumes_md = gui.add_markdown("")
        with gui.add_folder("Fusion and points"):
            self.theta_slider = gui.add_slider("θ (|S| ≤ θ)", min=0.01, max=1.0, step=0.01,
                                               initial_value=float(np.clip(round(s.theta, 2), 0.01, 1.0)))
            self.theta_slider.on_update(lambda _: self._changed("theta", lambda: self.theta_slider.value,
                                                                 self.set_theta))
            self.theta_note = gui.add_markdown("")
            self.conf_slider = gui.add_slider("min confidence", min=0.0, max=1.0, step=0.01, initial_value=0.0)
            self.conf_slider.on_update(lambda _: self._changed("min_confidence", lambda: self.conf_slider.value,
                                                                self.set_min_confidence))
            self.color_dropdown = gui.add_dropdown("colour", [m.value for m in ColorMode], initial_value="rgb")
            self.color_dropdown.on_update(lambda _: self._changed("color", lambda: ColorMode(self.color_dropdown.value),
                                                                  self.set_color))
            self.max_points_slider = gui.add_slider("max points (downsampling)", min=10_000, max=4_000_000,
                                                    step=10_000, initial_value=s.max_points)
            self.max_points_slider.on_update(lambda _: self._changed(
                "max_points", lambda: int(self.max_points_slider.value), self.set_max_points))
            self.outlier_number = gui.add_number("outlier error >", initial_value=s.outlier_threshold, min=0.0,
                                                 step=0.001)
            self.outlier_number.on_update(lambda _: self._changed(
                "outlier_threshold", lambda: float(self.outlier_number.value), self.set_outlier_threshold))
            self.theta_effect_checkbox = gui.add_checkbox(
                "outliers: closer / farther than θ = 1", initial_value=False,
                hint="green: θ-fusion at this θ moved the outlier closer to GT than θ = 1 (the plain expectation) "
                     "puts it; purple: farther; red: unchanged")
            self.theta_effect_checkbox.on_update(lambda _: self.set_outliers_by_theta(
                self.theta_effect_checkbox.value))
            self.others_checkbox = gui.add_checkbox("other views' points", initial_value=True)
            self.others_checkbox.on_update(lambda _: self.set_show_others(self.others_checkbox.value))
            self.mesh_checkbox = gui.add_checkbox("mesh.ply", initial_value=False)
            self.mesh_checkbox.on_update(lambda _: self.set_show_mesh(self.mesh_checkbox.value))
            self.ply_checkbox = gui.add_checkbox("points.ply", initial_value=False)
            self.ply_checkbox.on_update(lambda _: self.set_show_ply(self.ply_checkbox.value))
            self.frustum_dropdown = gui.add_dropdown("frustum images", list(FRUSTUM_IMAGE_MODES),
                                                     initial_value=s.frustum_images)
            self.frustum_dropdown.on_update(lambda _: self.set_frustum_images(self.frustum_dropdown.value))
            self.count_md = gui.add_markdown("")
            self.depth_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="depth (θ-fused)")
            self.kept_image = gui.add_image(np.zeros((8, 8, 3), np.uint8),
                                            label="kept probability mass at θ (0..1)")
            self.stats_md = gui.add_markdown("")
        self.diagnostics_folder = gui.add_folder("θ diagnostics", expand_by_default=False)
        with self.diagnostics_folder:
            self.diagnostics_md = gui.add_markdown("")
            self.theta_plot = gui.add_plotly(theta_sweep_figure(None, s.theta, None), aspect=1.2)
        with gui.add_folder("Downloads", expand_by_default=False):
            self.download_buttons = {}
            for kind, label in (("points", "fused cloud (points.ply)"), ("mesh", "mesh (mesh.ply)"),
                                ("depth", "current view's depth at θ (PFM)")):
                button = gui.add_button(label)
                button.on_click(lambda event, k=kind: self._download_clicked(k, event))
                self.download_buttons[kind] = button
        self.pixel_folder = gui.add_folder("Pixel (click the highlighted image)")
        with self.pixel_folder:
            self.pixel_md = gui.add_markdown("")
            self.curves_plot = gui.add_plotly(curves_figure([], None, s.theta), aspect=1.2)
        self.planes_folder = gui.add_folder("Hypothesis planes", expand_by_default=False)
        with self.planes_folder:
            self.plane_slider = gui.add_slider("plane", min=0, max=1, step=1, initial_value=0)
            self.plane_slider.on_update(lambda _: self._changed("plane", lambda: int(self.plane_slider.value),
                                                                 self.set_plane))
            self.plane_p_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="P of the plane")
            self.plane_s_image = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="S of the plane (−1..1)")
        self.slices_folder = gui.add_folder("Distance slices", expand_by_default=False)
        with self.slices_folder:
            self.slice_axis_dropdown = gui.add_dropdown("along", ["row", "column"], initial_value="row")
            self.slice_axis_dropdown.on_update(lambda _: self._changed(
                "slice_axis", lambda: self.slice_axis_dropdown.value,
                lambda a: self.set_slice(a, self.settings.slice_index)))
            self.slice_slider = gui.add_slider("index", min=0, max=1, step=1, initial_value=0)
            self.slice_slider.on_update(lambda _: self._changed(
                "slice_index", lambda: int(self.slice_slider.value),
                lambda i: self.set_slice(self.settings.slice_axis, i)))
            self.slice_plot = gui.add_plotly(slice_figure_placeholder(), aspect=1.2)

    # ------------------------------------------------------------------------------------------------ handlers

    def _changed(self, name: str, value: Callable[[], object], handler: Callable[[object], None]) -> None:
        """GUI callback: call ``handler(value())`` only when the widget's value differs from :attr:`settings`
        (handlers set the settings first and then the widgets, so widget echoes do not recompute twice).

        The value is read once the lock is held, not when the event arrived: viser queues the callbacks of a
        dragged slider on its thread pool while an update runs, and each one then reads the latest value, so
        the first recomputes for it and the rest find nothing changed (the latest value wins; no backlog of stale
        updates on a large run where one update takes a second)."""
        with self.lock:
            value = value()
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

    def set_outliers_by_theta(self, value: bool) -> None:
        """Colour the current view's outliers by θ's effect (closer to / farther from GT than at θ = 1)."""
        with self.lock:
            self.settings.outliers_by_theta = bool(value)
            if self.theta_effect_checkbox.value != bool(value):
                self.theta_effect_checkbox.value = bool(value)
            self._refresh_current()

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
            at_last = self.settings.stage == self.viewer.num_stages(self.settings.view)
            self.settings.run = index
            stages = self.viewer.num_stages(self.settings.view)
            self.settings.stage = stages if at_last else min(self.settings.stage, stages)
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

    def download(self, kind: str) -> tuple[str, bytes]:
        """(file name, content) of a download: ``points`` (points.ply), ``mesh`` (mesh.ply) or ``depth`` (the
        current view's last-stage depth at the current θ, as PFM). FileNotFoundError when the run lacks the file."""
        import tempfile

        from ramvsnet.io.pfm import write_pfm

        with self.lock:
            data, s = self.viewer.data, self.settings
            if kind in ("points", "mesh"):
                path = data.points_path if kind == "points" else data.mesh_path
                if path is None:
                    command = "fuse" if kind == "points" else "mesh"
                    raise FileNotFoundError(f"the run has no {kind}.ply (run `ramvsnet {command} RUN`)")
                return f"{Path(path).parent.name}_{Path(path).name}", Path(path).read_bytes()
            if kind != "depth":
                raise ValueError(f"unknown download {kind!r}")
            depth = self.viewer.depth(s.view, self.viewer.num_stages(s.view), s.theta)
            theta = s.theta if self.viewer.has_distance(s.view) else data.theta  # else: the stored depth map
            with tempfile.TemporaryDirectory() as folder:  # write_pfm writes files (atomically)
                target = Path(folder) / "depth.pfm"
                write_pfm(target, depth.astype(np.float32))
                content = target.read_bytes()
            return f"{s.view:08d}_theta{theta:.2f}.pfm", content

    def _download_clicked(self, kind: str, event) -> None:  # viser GuiEvent
        if event.client is None or event.client.client_id not in self.server.get_clients():
            return  # the browser that asked is gone
        try:
            name, content = self.download(kind)
        except FileNotFoundError as error:
            event.client.add_notification("not available", str(error), auto_close_seconds=5.0)
            return
        event.client.send_file_download(name, content)

    def stop(self) -> None:
        with self.lock:  # a sweep's redraw holds the lock: after this no callback of ours touches the GUI
            self._stopped = True
        self._worker.shutdown(wait=False, cancel_futures=True)
        self.server.stop()

    def wait_for_diagnostics(self, timeout: float = 60.0) -> bool:
        """Wait until the current view's θ sweep is computed and shown (True), or ``timeout`` seconds pass."""
        with self.lock:
            job = self._sweep_jobs.get((self.settings.run, self.settings.view))
        if job is not None:
            try:
                job.result(timeout)
            except TimeoutError:
                return False
        with self.lock:
            return self.viewer.cached_theta_sweep(self.settings.view)[0]

    # ------------------------------------------------------------------------------------------------ refreshes

    def _refresh_frustums(self) -> None:
        """(Re)draw the frustums whose look changed: the current view's at full size, highlighted, without its
        image (its points stay visible and clickable through it); the others at the size of
        :data:`FRUSTUM_IMAGE_MODES` with or without their images."""
        s = self.settings
        viewer = self.runs[0]
        scale_of_others, with_images = FRUSTUM_IMAGE_MODES[s.frustum_images]
        for view_id in self.view_ids:
            current = view_id == s.view
            state = (1.0, False) if current else (scale_of_others, with_images)
            if self._frustum_state.get(view_id) == state:
                self._frustums[view_id].color = (255, 60, 0) if current else (120, 120, 120)
                continue
            if view_id in self._frustums:
                self._frustums[view_id].remove()
            plane = viewer.frustum(view_id)
            scale = viewer.frustum_scale * state[0]
            self._frustums[view_id] = self.server.scene.add_camera_frustum(
                f"/frustums/view_{view_id:08d}", fov=plane.fov, aspect=plane.aspect, scale=scale,
                thickness=FRUSTUM_LINE_FRACTION * viewer.frustum_scale,
                image=_small(viewer.view(view_id).image) if state[1] else None,
                format="jpeg", wxyz=_quaternion_wxyz(plane.rotation), position=tuple(float(x) for x in plane.position),
                color=(255, 60, 0) if current else (120, 120, 120))
            self._frustums[view_id].on_click(lambda event, v=view_id: self._frustum_clicked(v, event))
            self._frustum_state[view_id] = state

    def set_frustum_images(self, mode: str) -> None:
        """``small`` (the other views' frustums at half size), ``full`` or ``off`` (no images)."""
        with self.lock:
            if mode not in FRUSTUM_IMAGE_MODES:
                raise ValueError(f"frustum images: one of {sorted(FRUSTUM_IMAGE_MODES)}")
            self.settings.frustum_images = mode
            self._refresh_frustums()

    def _refresh_all(self) -> None:
        s = self.settings
        viewer = self.viewer
        d, h, w = viewer.stage_shapes(s.view)[s.stage - 1]
        self._refresh_frustums()
        self.stage_dropdown.options = tuple(str(i) for i in range(1, viewer.num_stages(s.view) + 1))
        self.stage_dropdown.value = str(s.stage)
        self.stage_dropdown.disabled = not viewer.has_volumes
        self.plane_slider.max = max(d - 1, 1)
        s.plane = max(min(s.plane, d - 1), 0)
        self.plane_slider.value = s.plane
        limit = h - 1 if s.slice_axis == "row" else w - 1
        self.slice_slider.max = limit
        s.slice_index = min(s.slice_index, limit) if s.slice_index else limit // 2
        self.slice_slider.value = s.slice_index
        has_gt = viewer.view(s.view).gt_depth is not None
        has_distance = viewer.has_distance(s.view)
        theta_text = f"θ of the run {viewer.data.theta:g}" if has_distance else "no distance volumes"
        stage_text = f"stage {s.stage}: {d} planes at {h}×{w}" if viewer.has_volumes else \
            f"depth maps of `infer` at θ = {viewer.data.theta:g}, {h}×{w}"
        network = f"; {viewer.data.network_note}" if viewer.data.network_note else ""
        self.info_md.content = (f"**{viewer.data.name}**, {theta_text}; {stage_text}{network}"
                                + ("" if has_gt else f"  \n_{viewer.data.gt_note or 'no GT depth'}_"))
        # Without volumes: the stored depth maps only; the panels that read the volumes are off, and the note names
        # the command that adds them.
        self.volumes_md.content = "" if viewer.has_volumes else f"**volume panels off**: {viewer.data.volumes_note}"
        self.volumes_md.visible = not viewer.has_volumes
        for folder in (self.pixel_folder, self.planes_folder, self.slices_folder, self.diagnostics_folder):
            folder.visible = viewer.has_volumes
        self.theta_effect_checkbox.disabled = not (has_distance and has_gt)
        # Without distance volumes θ selects nothing (depth is the expectation over all planes): say so, and
        # offer neither the slider nor the S panels.
        self.theta_slider.disabled = not has_distance
        self.theta_note.content = "" if has_distance else (
            "_this run has no distance volumes: θ does not apply (depth is the expectation over all planes)_"
            if viewer.has_volumes else "_no volumes: θ cannot re-fuse the stored depth maps_")
        self.plane_s_image.visible = has_distance
        self.mesh_checkbox.disabled = viewer.data.mesh_path is None
        self.ply_checkbox.disabled = viewer.data.points_path is None
        self.download_buttons["mesh"].disabled = viewer.data.mesh_path is None
        self.download_buttons["points"].disabled = viewer.data.points_path is None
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
        return sum(self.viewer.point_count(v, s.min_confidence) for v in self.view_ids if v != s.view)

    def _refresh_current(self) -> None:
        """The θ-dependent part: re-fuse; push the depth image first (a software-rendered browser takes seconds
        over a 5 MB point cloud, and the 2D image is the quick answer to a θ change), then back-project and push
        the points, the count and the statistics."""
        s = self.settings
        viewer = self.viewer
        start = time.perf_counter()
        depth, kept = viewer.depth_and_kept_mass(s.view, s.stage, s.theta)  # one re-fusion for both
        fused = time.perf_counter()
        valid = depth[depth > 0]
        lo, hi = (float(valid.min()), float(valid.max())) if valid.size else (0.0, 1.0)
        self.depth_image.image = image_of(np.where(depth > 0, depth, np.nan), lo, hi)
        self.server.flush()
        effect = viewer.theta_effect(s.view, s.stage, depth) if s.outliers_by_theta else None
        confidence = viewer.stage_map(s.view, s.stage, viewer.view(s.view).confidence)
        shown = self._current_candidates = int(np.count_nonzero((depth > 0) & (confidence >= s.min_confidence)))
        # thinned to the point budget before back-projection and colouring, the same pixels every time
        cloud = viewer.cloud(s.view, s.stage, depth, s.min_confidence, s.color, s.outlier_threshold,
                             self._fraction(shown), effect=effect)
        self.server.scene.add_point_cloud("/cloud/current", cloud.points, cloud.colors,
                                          point_size=POINT_SIZE_PER_PIXEL * viewer.frustum_scale / max(depth.shape),
                                          precision="float32", point_shape="square", point_shading="flat")
        self.server.flush()
        pushed = time.perf_counter()
        self.timings_ms = {"refuse_ms": 1e3 * (fused - start), "points_ms": 1e3 * (pushed - fused)}
        s.point_count = int(cloud.points.shape[0])
        theta_text = f"θ = {s.theta:.2f}" if viewer.has_distance(s.view) else \
            "no θ: expectation" if viewer.has_volumes else f"stored depth, θ = {viewer.data.theta:g}"
        pixels = int(depth.size)
        with_depth = int((depth > 0).sum())
        low = "" if kept is None else f"; kept mass < 1 % at {100 * float((kept < 0.01).mean()):.1f} % of pixels"
        self.count_md.content = self._count_text(depth, with_depth, pixels, theta_text, low)
        self.kept_image.visible = kept is not None
        if kept is not None:
            self.kept_image.image = image_of(kept, 0.0, 1.0)
        self._refresh_stats(depth, None if effect is None else self._effect_text(depth, effect))

    def _count_text(self, depth: np.ndarray, with_depth: int, pixels: int, theta_text: str, low: str) -> str:
        """What the count says: how many of the view's pixels ``ramvsnet fuse`` would keep at this θ (the
        stricter of its confidence filter and the slider's, then the geometric check against the other views'
        stored depths), next to the total and the points shown."""
        s = self.settings
        viewer = self.viewer
        s.fused_count = None
        head = f"current view {s.view}: "
        if s.stage == viewer.num_stages(s.view):
            threshold = max(s.min_confidence, FusionConfig().min_confidence)
            mask = viewer.fusion_mask(s.view, depth, threshold)
            if mask is not None:
                s.fused_count = int(mask.sum())
                head += (f"**{s.fused_count:,} of {pixels:,} points pass fusion** (confidence ≥ {threshold:g} and "
                         f"the geometric check, {theta_text}); ")
        else:
            head += "_fusion's geometric check: last stage only_; "
        return (head + f"{s.point_count:,} shown; {with_depth:,} of {pixels:,} pixels have depth"
                + (f" ({theta_text}{low})" if low or s.fused_count is None else ""))

    def _effect_text(self, depth: np.ndarray, effect: np.ndarray) -> str:
        """How many of the current stage's outliers (``depth`` at the current θ) θ moved closer to or farther from
        GT than θ = 1, as the points show them."""
        s = self.settings
        error = self.viewer.error(s.view, s.stage, depth)
        outlier = np.nan_to_num(error, nan=0.0) > s.outlier_threshold
        closer, farther = int((outlier & (effect < 0)).sum()), int((outlier & (effect > 0)).sum())
        return (f"outliers at θ = {s.theta:.2f} against θ = 1: **{closer:,} closer** (green), **{farther:,} "
                f"farther** (purple), {int(outlier.sum()) - closer - farther:,} unchanged (red)")

    def _refresh_stats(self, depth: np.ndarray, effect_text: str | None = None) -> None:
        s = self.settings
        viewer = self.viewer
        if s.stage != viewer.num_stages(s.view):
            depth = viewer.depth(s.view, viewer.num_stages(s.view), s.theta)
        self._refresh_diagnostics(depth)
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
        if effect_text is not None:
            rows.append("\n" + effect_text)
        window = self._window_text(depth)
        if window is not None:
            rows.append("\n" + window)
        self.stats_md.content = "\n".join(rows)

    def _window_text(self, depth: np.ndarray) -> str | None:
        """Per stage, how much GT its hypothesis window holds and how much of the last stage's error (``depth`` at
        the current θ) lies where it does not: the pixels the ``window`` colour mode paints cyan."""
        stats = self.viewer.window_stats(self.settings.view, depth)
        if stats is None:
            return None
        parts = [f"stage {st.stage}: {100 * st.gt_in_window:.1f} % in, "
                 + ("–" if st.error_share_outside is None else f"{100 * st.error_share_outside:.0f} % of the error")
                 + " outside" for st in stats]
        return ("GT inside each stage's window (the `window` colour mode's cyan points lie outside): "
                + "; ".join(parts))

    def _refresh_diagnostics(self, depth: np.ndarray) -> None:
        """The θ-sweep plot of the current view with a marker at the current θ (``depth``: the last stage's at
        this θ); the sweep itself is computed once per view on the worker thread, which redraws when done."""
        s = self.settings
        viewer = self.viewer
        if not viewer.has_volumes:
            return
        done, sweep = viewer.cached_theta_sweep(s.view)
        if not done:
            key = (s.run, s.view)
            if key not in self._sweep_jobs:
                self.diagnostics_md.content = "_computing AbsRel per region over θ …_"
                self._sweep_jobs[key] = self._worker.submit(self._sweep_worker, key, viewer.theta_sweep_job(s.view))
            return
        at_theta = None if sweep is None else viewer.abs_rel_of(s.view, depth)
        title = f"view {s.view}, last stage"
        figure = self._sweep_figures.get((s.run, s.view))
        if figure is None:  # built once per view (tens of ms); a θ change only moves the marker
            figure = self._sweep_figures[(s.run, s.view)] = theta_sweep_figure(sweep, s.theta, at_theta, title)
        else:
            move_theta_marker(figure, s.theta, at_theta, title)
        self.theta_plot.figure = figure
        if sweep is None:
            self.diagnostics_md.content = "_needs GT depth and distance volumes_"
        else:
            best = int(np.nanargmin(sweep.abs_rel["all"])) if np.isfinite(sweep.abs_rel["all"]).any() else 0
            regions = "" if len(sweep.abs_rel) > 1 else "; the scene has no region masks: all pixels only"
            self.diagnostics_md.content = (f"θ on {sweep.thetas[0]:g}…{sweep.thetas[-1]:g} "
                                           f"(step {sweep.thetas[1] - sweep.thetas[0]:g}); lowest AbsRel (all) at "
                                           f"θ = {sweep.thetas[best]:g}{regions}")

    def _sweep_worker(self, key: tuple[int, int], job) -> None:
        """Worker thread: compute a sweep off the lock, file it, and redraw if its view is still the current one."""
        try:
            sweep = job()
        except Exception as error:  # shown, not raised: nobody joins the worker
            with self.lock:
                self._sweep_jobs.pop(key, None)
                if not self._stopped:
                    self.diagnostics_md.content = f"_θ sweep failed: {error}_"
            return
        with self.lock:
            run, view = key
            self.runs[run].store_theta_sweep(view, sweep)
            self._sweep_jobs.pop(key, None)
            if not self._stopped and (self.settings.run, self.settings.view) == key:
                s = self.settings
                self._refresh_diagnostics(self.viewer.depth(s.view, self.viewer.num_stages(s.view), s.theta))

    def _refresh_others(self) -> None:
        s = self.settings
        viewer = self.viewer
        if not s.show_others or len(self.view_ids) < 2:
            self.server.scene.add_point_cloud("/cloud/others", np.zeros((0, 3), np.float32),
                                              np.zeros((0, 3), np.uint8), visible=False)
            return
        fraction = self._fraction(self._current_candidates)  # the current view's points before thinning
        # A loop over views, each vectorised; the points are thinned before back-projection and colouring.
        clouds = [viewer.stored_cloud(v, s.min_confidence, s.color, s.outlier_threshold, fraction)
                  for v in self.view_ids if v != s.view]
        points = np.concatenate([c.points for c in clouds]) if clouds else np.zeros((0, 3), np.float32)
        colors = np.concatenate([c.colors for c in clouds]) if clouds else np.zeros((0, 3), np.uint8)
        size = viewer.view(s.view).size
        self.server.scene.add_point_cloud("/cloud/others", points, colors,
                                          point_size=POINT_SIZE_PER_PIXEL * viewer.frustum_scale / max(size),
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
                point_size=PLY_POINT_FRACTION * self.viewer.frustum_scale)

    def _refresh_curves(self) -> None:
        s = self.settings
        viewer = self.viewer
        if not viewer.has_volumes:
            self.last_curves = []
            return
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
        if not self.viewer.has_volumes:
            return
        prob, sdf = self.viewer.plane(s.view, s.stage, s.plane)
        self.plane_p_image.image = image_of(prob, 0.0, max(float(prob.max()), 1e-6))
        self.plane_s_image.image = image_of(sdf if sdf is not None else np.zeros_like(prob), -1.0, 1.0)

    def _refresh_slice(self) -> None:
        s = self.settings
        if not self.viewer.has_volumes:
            return
        _, h, w = self.viewer.stage_shapes(s.view)[s.stage - 1]
        limit = h - 1 if s.slice_axis == "row" else w - 1
        if self.slice_slider.max != limit:
            self.slice_slider.max = limit
        index = min(s.slice_index, limit)
        volume_slice = self.viewer.volume_slice(s.view, s.stage, s.slice_axis, index, s.theta)
        self.slice_plot.figure = slice_figure(volume_slice, f"stage {s.stage}, {s.slice_axis} {index}")


def slice_figure_placeholder():
    import plotly.graph_objects as go

    return go.Figure()
