"""What the workbench reads from a run folder: per view its image, depth, confidence, camera, GT and regions.

Everything but the volumes is read once at start (a few MB per view, 17 MB at 1152×864 with GT and region masks;
the views are read on a few threads); the volumes (tens of MB per view at 512×640, 240 MB as float32 at 1152×864)
are read on demand, only for the views shown, and cached by :class:`workbench.viewer.state.RunViewer`; at load
only their headers are checked. A run written without ``--save-volumes`` loads too (:attr:`RunData.has_volumes`
False): the viewer then shows the stored depth maps only, and :attr:`RunData.volumes_note` names the command that
adds the volumes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder, RunInfo, StageVolumes, VolumesLayout
from ramvsnet.io.images import read_image
from ramvsnet.io.parallel_reads import read_in_threads
from ramvsnet.models.fusion import FusionRule
from workbench.recording.ground_truth import SceneTruth

_log = logging.getLogger(__name__)

__all__ = ["RunData", "ViewData", "load_run_data"]

#: Threads that read the views at load.
LOAD_THREADS = 4


@dataclass(frozen=True)
class ViewData:
    """One reference view of a run.

    Attributes:
        view_id: the view id.
        image: (H, W, 3) uint8 RGB at the depth map's resolution.
        depth: (H, W) float32 depth as written by ``infer`` (θ of run.json), scene units.
        confidence: (H, W) float32 in [0, 1].
        intrinsic: (3, 3) float64 K of the (H, W) grid.
        extrinsic: (4, 4) float64 world→camera.
        gt_depth: (H, W) float32 GT depth (0 = unknown), or None.
        textureless, boundary: (H, W) bool region masks, or None.
    """

    view_id: int
    image: np.ndarray
    depth: np.ndarray
    confidence: np.ndarray
    intrinsic: np.ndarray
    extrinsic: np.ndarray
    gt_depth: np.ndarray | None = None
    textureless: np.ndarray | None = None
    boundary: np.ndarray | None = None

    @property
    def size(self) -> tuple[int, int]:
        return int(self.depth.shape[0]), int(self.depth.shape[1])

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates."""
        rot = self.extrinsic[:3, :3]
        return -rot.T @ self.extrinsic[:3, 3]


@dataclass
class RunData:
    """A run as the workbench sees it.

    Attributes:
        name: label shown in the GUI (model name and folder).
        model: "ramvsnet" or "casmvsnet".
        theta: θ of run.json.
        views: the reference views, run.json order.
        volumes_of: view id → its per-stage volumes (read from ``volumes/``).
        points_path, mesh_path: ``points.ply`` / ``mesh.ply`` when they exist.
        gt_note: why there is no GT (empty when there is).
        layouts: view id → its volumes' stage shapes and distance presence, from the headers (checked at load).
        fusion: the run's θ-fusion rule (fusion stages, fallback, ε) from run.json; θ itself is the slider's.
        has_volumes: whether the run has cached volumes (False: ``infer`` ran without ``--save-volumes``; the
            viewer has the stored depth maps only, and ``volumes_of`` is never called).
        volumes_note: without volumes, the sentence naming the command that adds them (empty otherwise).
        occlusion_of: view id → (how many of its source views hide each pixel's GT point, (H, W) int16 with −1
            where the view has no GT, or None where a source lacks GT depth; the number of sources), computed when
            first asked for (:meth:`workbench.recording.ground_truth.SceneTruth.occlusion`).
        window_of: (view id, stage from 1) → the stage's first and last hypothesis depths, each (H_s, W_s), read
            without the probability and distance volumes (``RunFolder.read_window``); None = take them from
            ``volumes_of``.
        network_note: how the network saw the images when that is not the run's own size (``infer --upscale``,
            ``--upscale-at``), for the GUI's run line; empty for a plain run.
    """

    name: str
    model: str
    theta: float
    views: list[ViewData]
    volumes_of: Callable[[int], list[StageVolumes]]
    points_path: Path | None = None
    mesh_path: Path | None = None
    gt_note: str = ""
    layouts: dict[int, VolumesLayout] = field(default_factory=dict)
    fusion: FusionRule = field(default_factory=lambda: FusionRule(theta=1.0))
    has_volumes: bool = True
    volumes_note: str = ""
    occlusion_of: Callable[[int], tuple[np.ndarray | None, int]] = field(default=lambda view_id: (None, 0))
    window_of: Callable[[int, int], tuple[np.ndarray, np.ndarray]] | None = None
    network_note: str = ""

    @property
    def has_distance(self) -> bool:
        """Whether the run has distance volumes (False: θ does not apply, or no volumes at all; unknown layouts of a
        run with volumes count as True)."""
        if not self.has_volumes:
            return False
        return not self.layouts or any(layout.has_sdf for layout in self.layouts.values())

    def view(self, view_id: int) -> ViewData:
        for view in self.views:
            if view.view_id == view_id:
                return view
        raise KeyError(view_id)

    @property
    def view_ids(self) -> list[int]:
        return [v.view_id for v in self.views]


def load_run_data(root: str | Path) -> RunData:
    """Read a run folder for the workbench.

    A run without any ``volumes/<id>.npz`` (``infer`` without ``--save-volumes``) loads with
    :attr:`RunData.has_volumes` False and a :attr:`RunData.volumes_note` naming the command that adds them.

    Raises:
        InputError: not a run folder, a volumes file whose headers disagree with each other or with run.json (every
            view's are checked here, before any server starts; no volume data is read), a view without volumes in a
            run where others have them, or a missing file of a listed view.
    """
    run = RunFolder.open(root)
    info = run.info()
    if not info.view_ids:
        raise InputError(run.root / "run.json", "view_ids", "the run has no views")
    command = f"ramvsnet infer {info.scene} --out {run.root} --save-volumes"
    has_volumes = any(run.volumes_path(view_id).is_file() for view_id in info.view_ids)
    volumes_note = "" if has_volumes else (f"no cached volumes in {run.root}: θ, the pixel curves, the planes and "
                                           f"the slices need them; add them with `{command}`")
    layouts = {view_id: run.volumes_layout(view_id) for view_id in info.view_ids} if has_volumes else {}
    truth = SceneTruth(info)  # the same GT on the run's grid as the recordings use
    size = tuple(info.size)  # every map is checked against it
    note = truth.note or ""

    def load_view(view_id: int) -> ViewData:
        image_path = run.image_path(view_id)
        if not image_path.is_file():
            raise InputError(image_path, "", "missing image of the run; re-run `ramvsnet infer`")
        cam = run.read_cam(view_id)
        depth = run.read_depth(view_id, size=size)
        gt = truth.view(view_id, occlusion=False)  # the occlusion counts on demand (occlusion_of)
        return ViewData(view_id=view_id, image=read_image(image_path), depth=depth.astype(np.float32),
                        confidence=np.nan_to_num(run.read_confidence(view_id, size=size)).astype(np.float32),
                        intrinsic=np.array(cam.intrinsic), extrinsic=np.array(cam.extrinsic),
                        gt_depth=gt.depth, textureless=gt.textureless, boundary=gt.boundary)

    views = read_in_threads(load_view, info.view_ids, LOAD_THREADS)  # in run.json order, first error first
    if not note and not any(v.gt_depth is not None for v in views):
        note = f"no GT depth in {info.scene}"
    if note:
        _log.warning(note)
    return RunData(name=f"{info.model} ({run.root.name})", model=info.model, theta=float(info.theta), views=views,
                   volumes_of=run.read_volumes,
                   points_path=run.points_path if run.points_path.is_file() else None,
                   mesh_path=run.mesh_path if run.mesh_path.is_file() else None, gt_note=note, layouts=layouts,
                   fusion=FusionRule.from_config(info.model_config, info.theta), has_volumes=has_volumes,
                   volumes_note=volumes_note, occlusion_of=truth.occlusion,
                   window_of=run.read_window if has_volumes else None, network_note=network_note(info))


def network_note(info: RunInfo) -> str:
    """The GUI's words for how the network saw a run's images: "" at the run's size, else the enlargement and,
    for ``--upscale-at edges``, where it applies (stages 2–3 and the maps near the plain depth's edges)."""
    if info.upscale == 1:
        return ""
    if info.upscale_at == "edges":
        return (f"network at {info.upscale}× near depth edges (maps and stages 2–3 there), 1× elsewhere and for "
                "stage 1")
    return f"network at {info.upscale}×"
