"""``ramvsnet check SCENE``: validate a scene folder and print a short summary.

Every problem a later command would hit in the input (missing files, malformed cam or pair files, images of
mixed sizes, depth maps of the wrong size) is reported here as one line naming the file and the field, exit 2.
Loading a scene for the other commands reads only headers; ``check`` then decodes every image, GT depth map and
region mask in full, so a truncated or corrupt file is caught here and not halfway through ``infer``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ramvsnet.data.scene_folder import SceneFolder, load_scene_folder

__all__ = ["read_all", "register", "run", "summarize"]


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


def run(args: argparse.Namespace) -> int:
    scene = load_scene_folder(args.scene)
    read_all(scene)
    print("\n".join(summarize(scene)))
    return 0
