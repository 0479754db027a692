"""Ground truth for a recording: GT depth, region masks and occlusion of a run's views, on the run's pixel grid.

The run's ``run.json`` names its scene folder. When the folder is still there and its images are the size the run
read (``input_size``), each view's GT depth and region masks are loaded and, if the run resized its input
(``--max-size``), resized with nearest-neighbour sampling to the run's size (no blending of depths across edges).
Otherwise the recording has no error maps, and :attr:`SceneTruth.note` says why. Where the view's source views (the
first N − 1 of its pair list, as ``infer`` used them) have GT depth too, the number of them that cannot see each
pixel's GT point is there as well (:mod:`ramvsnet.evaluation.visibility`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ramvsnet.data.scene_folder import SceneFolder, load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.geometry.stage_grid import stage_stride, to_stage_grid
from ramvsnet.inference.run_folder import RunInfo

__all__ = ["SceneTruth", "ViewTruth", "on_stage_grid"]


@dataclass(frozen=True)
class ViewTruth:
    """GT of one view on the run's grid (H, W); None where the scene has none.

    Attributes:
        depth: (H, W) float32 GT depth, scene units, 0 where unknown.
        boundary: (H, W) bool boundary-region mask.
        textureless: (H, W) bool textureless-region mask.
        hidden: (H, W) int16, how many of the view's source views hide the pixel's GT point behind another surface
            (:func:`ramvsnet.evaluation.visibility.source_visibility`); −1 where the view has no GT depth.
        sources: how many source views ``hidden`` counts over (0 without it).
    """

    depth: np.ndarray | None = None
    boundary: np.ndarray | None = None
    textureless: np.ndarray | None = None
    hidden: np.ndarray | None = None
    sources: int = 0


def _to_size(array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of an (H₀, W₀) map to ``size`` = (H, W) (bool maps stay bool)."""
    if array.shape == size:
        return array
    # INTER_NEAREST_EXACT follows the half-pixel convention of the data transforms (plain INTER_NEAREST does not).
    resized = cv2.resize(array.astype(np.float32), (size[1], size[0]), interpolation=cv2.INTER_NEAREST_EXACT)
    return resized > 0.5 if array.dtype == bool else resized.astype(array.dtype)


def on_stage_grid(full: np.ndarray, stage_shape: tuple[int, int]) -> np.ndarray | None:
    """A full-resolution (H, W) map subsampled to a stage grid (H_s, W_s): stage pixel j sits at full pixel s·j
    (:mod:`ramvsnet.geometry.stage_grid`, as eval and training take a stage's GT). Returns None when no
    power-of-two stride gives that grid."""
    try:
        stride = stage_stride(full.shape, stage_shape)
    except ValueError:
        return None
    return to_stage_grid(full, stride)


class SceneTruth:
    """The GT of a run's scene, or none (with the reason in :attr:`note`)."""

    def __init__(self, info: RunInfo) -> None:
        self.size: tuple[int, int] = tuple(info.size)
        self.num_views = int(info.num_views)
        self.scene: SceneFolder | None = None
        self.note: str | None = None
        if not str(info.scene).strip():  # e.g. a run written from another network's arrays without a scene
            self.note = "no ground truth: the run names no scene folder"
            return
        scene_dir = Path(info.scene)
        if not scene_dir.is_dir():
            self.note = f"no ground truth: the run's scene folder {scene_dir} is gone"
            return
        try:
            scene = load_scene_folder(scene_dir)
        except InputError as error:
            self.note = f"no ground truth: {error}"
            return
        if tuple(scene.image_size) != tuple(info.input_size):
            self.note = (f"no ground truth: {scene_dir} now has {scene.image_size[0]}×{scene.image_size[1]} images, "
                         f"the run read {info.input_size[0]}×{info.input_size[1]}")
            return
        self.scene = scene

    def view(self, view_id: int, occlusion: bool = True) -> ViewTruth:
        """The GT of one view on the run's grid (empty when the scene lacks the view or any GT); ``occlusion``
        False leaves ``hidden`` out (it reads the source views' GT: about 0.35 s a 1200×1600 view with 4 sources)."""
        if self.scene is None or view_id not in self.scene.views:
            return ViewTruth()
        view = self.scene.views[view_id]
        depth, boundary, textureless = view.load_depth(), view.load_boundary(), view.load_textureless()
        hidden, sources = self._hidden(view_id, depth) if occlusion else (None, 0)
        return ViewTruth(
            depth=None if depth is None else _to_size(depth, self.size),
            boundary=None if boundary is None else _to_size(boundary, self.size),
            textureless=None if textureless is None else _to_size(textureless, self.size),
            hidden=None if hidden is None else _to_size(hidden, self.size), sources=sources,
        )

    def occlusion(self, view_id: int) -> tuple[np.ndarray | None, int]:
        """(:attr:`ViewTruth.hidden`, :attr:`ViewTruth.sources`) of one view alone, on the run's grid."""
        if self.scene is None or view_id not in self.scene.views:
            return None, 0
        hidden, sources = self._hidden(view_id, self.scene.views[view_id].load_depth())
        return (None if hidden is None else _to_size(hidden, self.size)), sources

    def _hidden(self, view_id: int, depth: np.ndarray | None) -> tuple[np.ndarray | None, int]:
        """The source views' hiding counts at the scene's resolution and how many sources; (None, 0) unless the
        view (``depth``, already read) and each of its sources have GT depth."""
        from ramvsnet.evaluation.visibility import scene_depth, scene_view_visibility

        assert self.scene is not None
        scene = self.scene
        visibility, sources = scene_view_visibility(
            scene, view_id, self.num_views, lambda view: depth if view == view_id else scene_depth(scene, view))
        if visibility is None:
            return None, 0
        return np.where(visibility.seen < 0, -1, visibility.hidden).astype(np.int16), sources
