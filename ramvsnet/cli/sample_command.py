"""``ramvsnet sample NAME OUT``: write a bundled scene (``motorcycle``, ``demo``) as a scene folder."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Write a bundled scene as a scene folder OUT (images/, cams/, pair.txt, depths/ with dense GT, regions/,
gt/points.ply, scene.json):

  motorcycle  Middlebury 2014 Motorcycle, the rectified pair shipped by scikit-image (741x500, two views,
              baseline 193 mm, GT depth of both views from the GT disparity)
  demo        the small synthetic demo scene (9 views of 320x256, seed 2023), rendered in seconds
"""

NAMES = ("motorcycle", "demo")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sample", help="write a bundled scene (motorcycle, demo)",
                                   description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("name", metavar="NAME", choices=NAMES, help="which scene: " + ", ".join(NAMES))
    parser.add_argument("out", metavar="OUT", help="the scene folder to write (new or empty)")
    parser.add_argument("--overwrite", action="store_true", help="replace a scene folder already at OUT")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ramvsnet.samples import SAMPLES

    path = SAMPLES[args.name](args.out, overwrite=args.overwrite)
    print(path)
    return 0
