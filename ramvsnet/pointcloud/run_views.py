"""Loading a run folder's depth maps, confidences, cameras and images as validated arrays for fusion."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.io.images import read_image
from ramvsnet.io.pair_file import read_pair_file
from ramvsnet.io.parallel_reads import read_in_threads

_log = logging.getLogger(__name__)

__all__ = ["RunViews", "load_run_views"]


@dataclass(frozen=True)
class RunViews:
    """All views of a run, stacked (V views in run.json order).

    Attributes:
        view_ids: (V,) the view ids.
        depths: (V, H, W) float32 depth, scene units (0 = none).
        confidences: (V, H, W) float32 photometric confidence in [0, 1].
        intrinsics: (V, 3, 3) float64 for the (H, W) grid; extrinsics: (V, 4, 4) float64 world→camera.
        images: (V, H, W, 3) uint8 RGB at the depth maps' resolution.
        sources: per view, the source views (indices into view_ids) from pair.txt, best first, restricted to the
            views of the run.
    """

    view_ids: list[int]
    depths: np.ndarray
    confidences: np.ndarray
    intrinsics: np.ndarray
    extrinsics: np.ndarray
    images: np.ndarray
    sources: list[list[int]]


def load_run_views(run: RunFolder, depth_of: Callable[[int], np.ndarray] | None = None) -> RunViews:
    """Read every view of ``run``.

    Args:
        run: the run folder.
        depth_of: view id → (H, W) depth, replacing ``depth/`` (used for θ re-fusion); None reads ``depth/``.

    Raises:
        InputError: naming the file at fault: a missing depth, confidence, cam or image of a listed view, NaNs,
            maps or images whose size is not run.json's ``size``, a run with fewer than two views.
    """
    info = run.info()
    size = tuple(info.size)
    if len(info.view_ids) < 2:
        raise InputError(run.root / "run.json", "view_ids", f"fusion needs at least two views, got "
                                                            f"{len(info.view_ids)}")

    def load_view(view: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        depth = run.read_depth(view, size=size) if depth_of is None else depth_of(view)
        source = run.depth_path(view) if depth_of is None else run.volumes_path(view)  # where the depth came from
        if depth.shape != size:  # the reader checks the map; a depth_of's depth is checked here
            raise InputError(source, "size", f"is {depth.shape[0]}×{depth.shape[1]}, run.json says "
                                             f"{size[0]}×{size[1]}")
        if not np.isfinite(depth).all():
            raise InputError(source, "depth", f"{int((~np.isfinite(depth)).sum())} non-finite values")
        conf = run.read_confidence(view, size=size)  # of run.json's size, or an InputError naming it
        image_path = run.image_path(view)
        if not image_path.is_file():
            raise InputError(image_path, "", "missing image of the run (colours for fusion)")
        image = read_image(image_path)
        if image.shape[:2] != size:
            raise InputError(image_path, "size", f"is {image.shape[0]}×{image.shape[1]}, expected "
                                                 f"{size[0]}×{size[1]}")
        cam_path = run.cam_path(view)
        if not cam_path.is_file():
            raise InputError(cam_path, "", "missing camera of the run")
        cam = run.read_cam(view)
        return (depth.astype(np.float32), np.nan_to_num(conf, nan=0.0).astype(np.float32), cam.intrinsic,
                cam.extrinsic, image)

    loaded = read_in_threads(load_view, info.view_ids)  # in view order; the first error in view order
    depths, confs, ks, es, images = (list(column) for column in zip(*loaded))
    if not run.pair_path.is_file():
        raise InputError(run.pair_path, "", "missing pair file of the run")
    pairs = read_pair_file(run.pair_path)
    index = {view: i for i, view in enumerate(info.view_ids)}
    sources = []
    for view in info.view_ids:
        listed = [src for src, _ in pairs.get(view, [])]
        missing = [src for src in listed if src not in index]
        if view not in pairs:
            _log.warning(f"{run.pair_path}: view {view} is not listed; it has no source views")
        elif missing:
            _log.warning(f"{run.pair_path}: view {view}: source views {missing} are not in the run; skipped")
        sources.append([index[src] for src in listed if src in index and src != view])
    return RunViews(view_ids=list(info.view_ids), depths=np.stack(depths), confidences=np.stack(confs),
                    intrinsics=np.stack(ks), extrinsics=np.stack(es), images=np.stack(images), sources=sources)
