"""Is this GT scene the one the run was made from? Checked before any metric, so an unrelated ``--gt`` never scores.

Metrics against another scene's ground truth look plausible (depth ranges of synthetic scenes overlap), so
``evaluate`` first compares what the run recorded with what the scene holds: every view of the run is a view of
the scene; the scene's images have the size the run was made from (run.json ``input_size``); and each view's
camera in RUN/cams matches the scene's: the same extrinsic, the scene's intrinsics rescaled to the run's size (the
half-pixel mapping ``infer --max-size`` uses) and the same depth range. Runs written by another network
(:func:`ramvsnet.write_run`, run.json ``model_config.foreign``) may have resized by another convention and chosen
their own depth ranges: their principal point may be off by up to a pixel and the depth range is not compared.

A scene with no ground truth at all (no GT depth for any of the run's views, no ``gt/points.ply``, no
``gt/mesh.ply``, no ``sfm/``) is refused too: there is nothing to score.
"""

from __future__ import annotations

import numpy as np

from ramvsnet.data.scene_folder import SceneFolder
from ramvsnet.errors import InputError
from ramvsnet.geometry.projection import scale_intrinsics_for_resize
from ramvsnet.inference.run_folder import RunFolder, RunInfo

__all__ = ["check_gt_matches_run", "check_scene_has_gt"]

_HINT = "is --gt the scene this run was made from?"


def _ids(ids: list[int]) -> str:
    return ", ".join(str(i) for i in ids[:5]) + (f" … ({len(ids)} in all)" if len(ids) > 5 else "")


def _numbers(values: np.ndarray) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.asarray(values).ravel())


def check_scene_has_gt(scene: SceneFolder, info: RunInfo) -> None:
    """InputError naming the scene when it holds no ground truth for the run (nothing to evaluate)."""
    from ramvsnet.evaluation.sfm_metrics import has_sfm_points

    depth = any(scene.views[v].depth_path is not None for v in info.view_ids if v in scene.views)
    if not (depth or scene.gt_points_path or scene.gt_mesh_path or has_sfm_points(scene.root)):
        raise InputError(scene.root, "", "has no ground truth for this run (no depths/ for its views, no "
                                         "gt/points.ply, gt/mesh.ply or sfm/): nothing to evaluate; pass --gt "
                                         "SCENE with ground truth")


def check_gt_matches_run(run: RunFolder, info: RunInfo, scene: SceneFolder) -> None:
    """InputError naming the scene file and what differs unless ``scene`` is the scene the run was made from.

    Args:
        run: the run folder (its cams/ are read: a few small text files).
        info: its run.json.
        scene: the GT scene about to be scored against.

    Raises:
        InputError: a run view the scene lacks; another image size; another camera (extrinsic, intrinsics or
            depth range) for a view.
    """
    missing = [v for v in info.view_ids if v not in scene.views]
    if missing:
        raise InputError(scene.root / "pair.txt", f"view {missing[0]}",
                         f"the run has views {_ids(list(info.view_ids))}, this scene lacks {_ids(missing)}; {_HINT}")
    foreign = bool(info.model_config.get("foreign"))
    input_size = tuple(int(n) for n in info.input_size)
    size = tuple(int(n) for n in info.size)
    scene_size = tuple(int(n) for n in scene.image_size)
    # a foreign run without a scene records its own depth size as input size: nothing to compare then
    if scene_size != input_size and not (foreign and input_size == size):
        raise InputError(scene.root / "images", "size",
                         f"{scene_size[0]}×{scene_size[1]} images, the run was made from {input_size[0]}×"
                         f"{input_size[1]} images (run.json input_size); {_HINT}")
    scale_x, scale_y = size[1] / scene_size[1], size[0] / scene_size[0]
    for view_id in info.view_ids:
        _compare_camera(run, view_id, scene, scale_x, scale_y, foreign)


def _compare_camera(run: RunFolder, view_id: int, scene: SceneFolder, scale_x: float, scale_y: float,
                    foreign: bool) -> None:
    run_cam = run.read_cam(view_id)
    gt_cam = scene.views[view_id].cam
    path = scene.root / "cams" / f"{view_id:08d}_cam.txt"
    source = path if path.is_file() else scene.root

    def differs(field: str, what: str, ours: np.ndarray, theirs: np.ndarray) -> InputError:
        return InputError(source, f"view {view_id} {field}",
                          f"{what} differs from the run's (scene {_numbers(theirs)}, run {_numbers(ours)}); {_HINT}")

    run_e, gt_e = np.asarray(run_cam.extrinsic, np.float64), np.asarray(gt_cam.extrinsic, np.float64)
    if not np.allclose(run_e[:3, :3], gt_e[:3, :3], rtol=0.0, atol=1e-5):
        raise differs("extrinsic", "the rotation", run_e[:3, :3].ravel(), gt_e[:3, :3].ravel())
    translation_tol = 1e-5 * (1.0 + float(np.abs(gt_e[:3, 3]).max()))
    if not np.allclose(run_e[:3, 3], gt_e[:3, 3], rtol=0.0, atol=translation_tol):
        raise differs("extrinsic", "the translation", run_e[:3, 3], gt_e[:3, 3])
    expected = scale_intrinsics_for_resize(np.asarray(gt_cam.intrinsic, np.float64), scale_x, scale_y)
    got = np.asarray(run_cam.intrinsic, np.float64)
    focal_ours, focal_theirs = got[[0, 1], [0, 1]], expected[[0, 1], [0, 1]]
    centre_ours, centre_theirs = got[[0, 1], [2, 2]], expected[[0, 1], [2, 2]]
    if not np.allclose(focal_ours, focal_theirs, rtol=1e-3 if foreign else 1e-5, atol=0.0):
        raise differs("intrinsic", "the focal length (fx, fy at the run's size)", focal_ours, focal_theirs)
    if not np.allclose(centre_ours, centre_theirs, rtol=0.0, atol=1.0 if foreign else 1e-3):
        raise differs("intrinsic", "the principal point (cx, cy at the run's size)", centre_ours, centre_theirs)
    if not foreign:
        ours, theirs = np.array(run_cam.depth_range), np.array(gt_cam.depth_range)
        if not np.allclose(ours, theirs, rtol=1e-5, atol=0.0):
            raise differs("depth range", "the depth range (near, far)", ours, theirs)
