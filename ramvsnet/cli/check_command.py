"""``ramvsnet check SCENE``: validate a scene folder and print a short summary.

Every problem a later command would hit in the input (missing files, malformed cam or pair files, images of
mixed sizes, depth maps of the wrong size) is reported here as one line naming the file and the field, exit 2.
Loading a scene for the other commands reads only headers; ``check`` then decodes every image, GT depth map and
region mask in full, so a truncated or corrupt file is caught here and not halfway through ``infer``. A view that
pair.txt lists without source views is refused as ``infer`` and ``train`` refuse it. The optional files the summary
reports on (``gt/mesh.ply``, ``gt/points.ply``, ``scene.json``, ``sfm/*.npy``) are read too: the PLY files loaded,
scene.json parsed, every SfM points array loaded and checked, so "yes" means the file is usable.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ramvsnet.data.scene_folder import SceneFolder, load_scene_folder
from ramvsnet.errors import InputError

__all__ = ["check_sources", "read_all", "read_extras", "register", "run", "summarize"]


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "check",
        help="validate a scene folder and summarise it",
        description="Validate a scene folder (images/, cams/, pair.txt, optional depths/ and regions/) and print "
                    "its views, image size, depth range and which optional parts exist. A malformed input "
                    "exits with status 2 and one line naming the file and the field.",
    )
    parser.add_argument("scene", type=Path, metavar="SCENE", help="the scene folder to check")
    parser.set_defaults(func=run)


def summarize(scene: SceneFolder) -> list[str]:
    """The summary lines ``ramvsnet check`` prints."""
    height, width = scene.image_size
    near, far = scene.depth_range()
    sources = [len(s) for s in scene.pairs.values()]
    depths = sum(v.depth_path is not None for v in scene.views.values())
    regions = sum(v.textureless_path is not None and v.boundary_path is not None for v in scene.views.values())
    suffixes = sorted({v.image_path.suffix.lower() for v in scene.views.values()})
    optional = {
        "GT depth": f"{depths}/{len(scene.views)} views",
        "region masks": f"{regions}/{len(scene.views)} views",
        "gt/mesh.ply": "yes" if scene.gt_mesh_path else "no",
        "gt/points.ply": "yes" if scene.gt_points_path else "no",
        "scene.json": "yes" if scene.scene_json_path else "no",
        "sfm/ points": f"{len(_sfm_files(scene))}/{len(scene.views)} views" if (scene.root / "sfm").is_dir() else "no",
    }
    lines = [
        f"scene: {scene.name} ({scene.root})",
        f"views: {len(scene.views)} ({', '.join(suffixes)}), sources per view {min(sources)}..{max(sources)}",
        f"image size: {height}×{width} (H×W)",
        f"depth range: {near:g} .. {far:g} (scene units)",
    ]
    lines += [f"{name}: {value}" for name, value in optional.items()]
    return lines


def read_all(scene: SceneFolder) -> None:
    """Decode every image, GT depth map (and its GT mask) and region mask of ``scene``, one view at a time.

    Raises:
        InputError: naming the first file that is truncated, corrupt or of the wrong size.
    """
    for view in scene.views.values():
        view.load_image()
        view.load_depth()
        view.load_textureless()
        view.load_boundary()


def check_sources(scene: SceneFolder) -> None:
    """InputError naming pair.txt and the view when a view has no source views (``infer`` and ``train`` take every
    view as a reference and refuse such a view with the same line)."""
    for view, sources in scene.pairs.items():
        if not sources:
            raise InputError(scene.root / "pair.txt", f"view {view}", "has no source views")


def _sfm_files(scene: SceneFolder) -> list[Path]:
    """The views' ``sfm/<id>.npy`` files that exist, in view order (what ``eval`` reads)."""
    paths = (scene.root / "sfm" / f"{view:08d}.npy" for view in scene.views)
    return [path for path in paths if path.is_file()]


def _read_scene_json(path: Path) -> None:
    from ramvsnet.io.json_object import parse_json_object

    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(path, "", f"cannot read scene.json ({error})") from None
    parse_json_object(text, path, "")


def _read_ply(path: Path, mesh: bool) -> None:
    """Load a GT PLY: finite 3D vertices, at least one, and faces when it is the ``mesh``."""
    import numpy as np

    from ramvsnet.pointcloud.ply import load_ply

    geometry = load_ply(path)
    vertices = np.asarray(getattr(geometry, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise InputError(path, "vertex", "no 3D vertices")
    if not np.isfinite(vertices).all():
        raise InputError(path, "vertex", f"{int((~np.isfinite(vertices)).any(axis=1).sum())} non-finite points")
    if mesh and len(getattr(geometry, "faces", ())) == 0:
        raise InputError(path, "face", "a GT mesh needs faces; this PLY has none")


def read_extras(scene: SceneFolder) -> None:
    """Read the optional files the summary reports on: gt/mesh.ply and gt/points.ply (loaded, finite vertices, a
    mesh with faces), scene.json (a JSON object) and every sfm/*.npy ((M, 3) u, v, depth with depths > 0).

    Raises:
        InputError: naming the first file that cannot be read or holds the wrong kind of data.
    """
    if scene.gt_mesh_path is not None:
        _read_ply(scene.gt_mesh_path, mesh=True)
    if scene.gt_points_path is not None:
        _read_ply(scene.gt_points_path, mesh=False)
    if scene.scene_json_path is not None:
        _read_scene_json(scene.scene_json_path)
    sfm_files = _sfm_files(scene)
    if sfm_files:
        from ramvsnet.evaluation.sfm_metrics import read_sfm_points

        for path in sfm_files:
            read_sfm_points(path)


def run(args: argparse.Namespace) -> int:
    scene = load_scene_folder(args.scene)
    check_sources(scene)
    read_all(scene)
    read_extras(scene)
    print("\n".join(summarize(scene)))
    return 0
