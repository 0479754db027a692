"""``ramvsnet import colmap|cascade-stereo``: foreign data as this project's scene folders and weights."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ramvsnet.cli.options import add_quiet_flag
from ramvsnet.io.cam_file import DEFAULT_DEPTH_NUM, MAX_DEPTH_NUM

COLMAP_DESCRIPTION = """\
Import a COLMAP sparse model (cameras, images and points3D, as .bin or .txt) and its images as a scene folder:
images/, cams/, pair.txt, scene.json, plus sfm/ with each view's observed SfM points. Pinhole cameras
(PINHOLE, SIMPLE_PINHOLE) are taken as they are. A model with lens distortion (SIMPLE_RADIAL, OPENCV, ...; what
COLMAP's mapper gives a hand-held capture) is refused unless --undistort: then pycolmap's undistort_images
(COLMAP's image_undistorter, default options) first writes a pinhole copy of the model and its images into the
staging folder, and that copy is imported (scene.json's "undistortion" says so). Importing the sparse/ and
images/ of COLMAP's own image_undistorter gives the same scene.

Views are numbered in COLMAP image-name order (scene.json maps names to ids). Cam files follow this project's
pixel convention (pixel centres at integer coordinates): the principal point is COLMAP's minus 0.5.

One image size: COLMAP's undistorter gives each image its own size, so every image is cropped to the smallest
height and the smallest width over the views, centred (top = (H - h) // 2, left = (W - w) // 2; the principal
point shifts by it). With --max-size the crop is then shrunk (never enlarged) so that its longer side is at
most PX, with K rescaled by the half-pixel convention, c' = s (c + 0.5) - 0.5. An image that needs neither is
copied byte for byte; any other is written as PNG.

Depth range per view: the 1st and 99th percentiles (lo, hi) of the depths of the SfM points the view observes,
widened by --depth-margin M: DEPTH_MIN = lo (1 - M), DEPTH_MAX = hi (1 + M), --depth-num planes.

pair.txt: MVSNet's view-selection score summed over the SfM points two views share, G(theta) of the
triangulation angle (theta0 5 deg, sigma1 1, sigma2 10); the best --sources per view.

sfm/<id>.npy: float32 (M, 3) rows (u, v, depth): each observed SfM point projected into the written image
(pixels, centres at integers) and its camera z, in the model's units. `ramvsnet eval` scores depth against them
when the scene has no GT depth.

The scene is built next to OUT and renamed into place when complete. An existing OUT is refused unless it is an
empty folder, or a scene folder (with cams/ or pair.txt) and --overwrite is given; any other folder (a COLMAP
project, say) is never replaced, and OUT may not be or contain MODEL_DIR or IMAGES_DIR.
"""

CASCADE_DESCRIPTION = """\
Convert a CasMVSNet checkpoint of alibaba/cascade-stereo (read with torch.load(weights_only=True), nothing is
unpickled) into casmvsnet weights (safetensors) with a JSON card beside them, for `ramvsnet infer --model
casmvsnet --weights W.safetensors`. Every tensor is checked on the way: a checkpoint holding NaN or infinite
values is refused, naming the tensor. An existing W.safetensors (or its card W.json) is refused unless
--overwrite, and even then only a ramvsnet weights file is replaced.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("import", help="import a COLMAP model as a scene, or cascade-stereo weights",
                                   description="Import foreign data: `colmap` (a COLMAP sparse model and its images "
                                               "as a scene folder) or `cascade-stereo` (a CasMVSNet checkpoint as "
                                               "casmvsnet weights).")
    kinds = parser.add_subparsers(dest="kind", metavar="KIND", parser_class=type(parser))
    parser.set_defaults(func=lambda args: _no_kind(parser))

    colmap = kinds.add_parser("colmap", help="a COLMAP model (bin or txt; pinhole, or any with --undistort) as a scene "
                                        "folder",
                              description=COLMAP_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    colmap.add_argument("model", type=Path, metavar="MODEL_DIR",
                        help="COLMAP model folder holding cameras, images and points3D (.bin or .txt), e.g. the "
                             "undistorter's sparse/")
    colmap.add_argument("--images", type=Path, required=True, metavar="IMAGES_DIR",
                        help="folder the model's image names are relative to, e.g. the undistorter's images/")
    colmap.add_argument("--out", type=Path, required=True, metavar="SCENE", help="scene folder to create")
    colmap.add_argument("--max-size", type=int, metavar="PX",
                        help="shrink the images so that their longer side is at most PX (default: keep the size)")
    colmap.add_argument("--sources", type=int, default=10, metavar="N",
                        help="source views per view in pair.txt (default 10)")
    colmap.add_argument("--depth-num", type=int, default=DEFAULT_DEPTH_NUM, metavar="D",
                        help=f"DEPTH_NUM written in the cam files, 2-{MAX_DEPTH_NUM} (default {DEFAULT_DEPTH_NUM})")
    colmap.add_argument("--depth-margin", type=float, default=0.1, metavar="M",
                        help="relative widening of the 1st-99th percentile depth range (default 0.1)")
    colmap.add_argument("--undistort", action="store_true",
                        help="undistort non-pinhole cameras with pycolmap first (default: refuse them)")
    colmap.add_argument("--overwrite", action="store_true",
                        help="replace an existing scene folder at --out (only a scene folder, with cams/ or "
                             "pair.txt; never a folder holding the model or the images)")
    add_quiet_flag(colmap)
    colmap.set_defaults(func=run_colmap)

    cascade = kinds.add_parser("cascade-stereo", help="a CasMVSNet checkpoint of alibaba/cascade-stereo as "
                                                      "casmvsnet weights", description=CASCADE_DESCRIPTION,
                               formatter_class=argparse.RawDescriptionHelpFormatter)
    cascade.add_argument("checkpoint", type=Path, metavar="CKPT", help="the cascade-stereo checkpoint (.ckpt)")
    cascade.add_argument("--out", type=Path, required=True, metavar="W.safetensors",
                         help="weights file to write (its card goes beside it; refused if either exists, unless "
                              "--overwrite)")
    cascade.add_argument("--overwrite", action="store_true",
                         help="replace an existing weights file at --out and its card (only a ramvsnet weights file)")
    cascade.set_defaults(func=run_cascade_stereo)


def _no_kind(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def run_colmap(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ramvsnet.importers.colmap import ColmapImportConfig, import_colmap

    config = ColmapImportConfig(max_size=args.max_size, sources=args.sources, depth_num=args.depth_num,
                                depth_margin=args.depth_margin, undistort=args.undistort)
    bars: list[tqdm] = []

    def tick(count: int, total: int) -> None:  # the bar starts with the first written view, after every check
        if not bars:
            bars.append(tqdm(total=total, unit="view", desc="import colmap", disable=args.quiet,
                             file=sys.stderr))
        bars[0].update(count)

    try:
        out = import_colmap(args.model, args.images, args.out, config, overwrite=args.overwrite, progress=tick)
    finally:
        for bar in bars:
            bar.close()
    print(out)
    return 0


def run_cascade_stereo(args: argparse.Namespace) -> int:
    from ramvsnet.errors import InputError

    try:
        from ramvsnet.importers.cascade_stereo import import_cascade_stereo
    except ModuleNotFoundError as error:
        if error.name != "ramvsnet.importers.cascade_stereo":
            raise
        raise InputError(args.checkpoint, "", "the cascade-stereo importer is not available in this installation "
                                              "(no module ramvsnet.importers.cascade_stereo)") from None
    print(import_cascade_stereo(args.checkpoint, args.out, overwrite=args.overwrite))
    return 0
