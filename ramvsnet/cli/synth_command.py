"""``ramvsnet synth OUT --scenes N --views V --height H --width W --seed S``: synthetic scenes with GT."""

from __future__ import annotations

import argparse
import sys

from ramvsnet.cli.options import add_quiet_flag
from ramvsnet.synth.config import RIGS, SynthConfig

DESCRIPTION = """\
Render synthetic MVS scenes with exact ground truth on the CPU (open3d ray casting): a textured ground and
6-8 objects (primitives, noise-displaced blobs, thin parts, concavities), real photographs and materials from
scikit-image, deliberate textureless patches, several lightings, a DTU-like rig (cameras on a spherical cap,
depths about 425-935 mm, units mm). Each scene is written as OUT/scene_0000, OUT/scene_0001, ...: images/,
lightings/<k>/, cams/, pair.txt, depths/ (GT), gt/mesh.ply, gt/points.ply, regions/ (textureless and
boundary masks) and scene.json. The same seed and options give the same bytes. Scenes appear only when all
are complete.

Realism switches (all off by default, which renders exactly what earlier versions rendered; docs/SYNTH.md
gives every range and its render-time cost):
  --photometric   per-view camera: exposure (log-normal, within +-30 %), white balance (+-8 % per channel),
                  shot + read noise in linear space, cos^4 vignetting, defocus blur (sigma 0-0.8 px at 512 px
                  width), JPEG (quality 75-95). GT depth unchanged.
  --shadows       cast shadows (one occlusion ray per pixel and light), ambient occlusion (8 short rays), and
                  specular materials from matte to glossy (k_s 0.02-0.6, shininess 5-400).
  --clutter       the objects stand on a table in a room: a table edge, a floor 680-800 mm below, a back wall
                  (textureless half the time) and 5-8 background objects (cabinets, bins, crates, thin lamps)
                  1.05-2.1 m out; the visible depth range, so each cam's, grows with them.
  --rig R         dtu (default: the original cap), dtu-varied (distance 550-750 mm, neighbours 50-100 mm
                  apart), stereo (Middlebury-like parallel line of at most 9 views, 50-60 px disparity
                  range at 512 px width),
                  orbit (hand-held ring around the scene).
  --realistic     --photometric and --shadows together (the rig stays as given, --clutter is separate: the
                  shipped weights were trained on --realistic scenes, and it keeps rendering those).
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("synth", help="render synthetic scenes with ground truth",
                                   description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    defaults = SynthConfig()
    parser.add_argument("out", metavar="OUT", help="output folder; scenes go in OUT/scene_XXXX")
    parser.add_argument("--scenes", type=int, default=1, help="number of scenes (default 1)")
    parser.add_argument("--views", type=int, default=defaults.views, help=f"views per scene (default "
                                                                          f"{defaults.views}, as DTU)")
    parser.add_argument("--height", type=int, default=defaults.height, help=f"image height in pixels "
                                                                            f"(default {defaults.height})")
    parser.add_argument("--width", type=int, default=defaults.width, help=f"image width in pixels "
                                                                          f"(default {defaults.width})")
    parser.add_argument("--seed", type=int, default=defaults.seed, help="random seed (default 0)")
    parser.add_argument("--lightings", type=int, default=defaults.lightings,
                        help=f"lighting conditions per view (default {defaults.lightings}, as DTU); images/ holds "
                             f"lighting L//2, lightings/<k>/ all of them when L > 1")
    parser.add_argument("--depth-num", type=int, default=defaults.depth_num,
                        help=f"DEPTH_NUM written in the cam files (default {defaults.depth_num})")
    parser.add_argument("--noise", type=float, default=defaults.noise_sigma,
                        help=f"sensor noise standard deviation, fraction of full scale (default "
                             f"{defaults.noise_sigma})")
    parser.add_argument("--photometric", action="store_true",
                        help="per-view exposure, white balance, shot/read noise, vignetting, defocus and JPEG "
                             "(replaces --noise)")
    parser.add_argument("--shadows", action="store_true",
                        help="cast shadows, ambient occlusion and a wider range of specular materials")
    parser.add_argument("--clutter", action="store_true",
                        help="a table in a room: table edge, floor, back wall and background objects")
    parser.add_argument("--rig", choices=RIGS, default=defaults.rig,
                        help=f"camera rig (default {defaults.rig}); see the list above")
    parser.add_argument("--realistic", action="store_true",
                        help="--photometric and --shadows together; the rig and --clutter stay as given")
    parser.add_argument("--overwrite", action="store_true",
                        help="allow OUT to hold scenes already; the ones with the same names are replaced")
    add_quiet_flag(parser)
    parser.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> SynthConfig:
    """The :class:`SynthConfig` the parsed options ask for (``--realistic`` = ``--photometric --shadows``),
    validated."""
    config = SynthConfig(views=args.views, height=args.height, width=args.width, lightings=args.lightings,
                         seed=args.seed, depth_num=args.depth_num, noise_sigma=args.noise,
                         photometric=args.photometric or args.realistic, shadows=args.shadows or args.realistic,
                         clutter=args.clutter, rig=args.rig)
    config.validate()
    return config


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ramvsnet.synth.scene_writer import generate_scenes

    config = config_from_args(args)
    bars: list[tqdm] = []

    def tick(count: int) -> None:  # the bar starts with the first rendered view, after the checks on OUT
        if not bars:
            bars.append(tqdm(total=args.scenes * args.views, unit="view", desc="synth", disable=args.quiet,
                             file=sys.stderr))
        bars[0].update(count)

    try:
        paths = generate_scenes(args.out, config, args.scenes, overwrite=args.overwrite, progress=tick)
    finally:
        for bar in bars:
            bar.close()
    for path in paths:
        print(path)
    return 0
