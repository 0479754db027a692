"""``ramvsnet eval RUN [--gt SCENE]``: depth, point-cloud and mesh metrics; JSON on stdout and RUN/metrics.json."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ramvsnet.cli.options import accept_negative_numbers, add_quiet_flag


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval", help="depth, point-cloud and mesh metrics against a scene's ground truth",
        description="Depth metrics per view and region (boundary, textureless, other); for a scene with sfm/ "
                    "(`ramvsnet import colmap`) depth at the SfM points (block \"sfm\": AbsRel, median relative "
                    "error, share within 1 % and 2 %, coverage); point-cloud accuracy / "
                    "completeness / overall (DTU protocol) and precision / recall / F-score at --tau (Tanks and "
                    "Temples protocol), mesh accuracy and completeness. Prints JSON and writes RUN/metrics.json.")
    parser.add_argument("run", type=Path, help="run folder")
    parser.add_argument("--gt", type=Path, help="scene folder with ground truth (default: run.json's scene)")
    parser.add_argument("--tau", type=float, default=1.0, help="F-score threshold, scene units (default 1)")
    parser.add_argument("--downsample", type=float, default=0.2, help="DTU voxel downsampling (default 0.2)")
    parser.add_argument("--max-dist", type=float, default=20.0, help="DTU distance cut (default 20)")
    parser.add_argument("--obs-mask", type=Path, help="DTU's ObsMask .mat (ObsMask, BB, Res) or an .npz with "
                        "mask (X,Y,Z), origin (3,), resolution")
    parser.add_argument("--ground-plane", type=float, nargs=4, metavar=("A", "B", "C", "D"),
                        help="DTU ground plane; GT kept where A·x + B·y + C·z + D > 0")
    parser.add_argument("--alignment", type=Path, help="Tanks and Temples 4×4 alignment text file")
    parser.add_argument("--crop", type=Path, help="Tanks and Temples crop volume .json")
    parser.add_argument("--theta", type=str, help="comma list, e.g. 0.1,0.2,0.5,1.0: θ ablation (re-fuse, fuse, "
                        "DTU metrics per θ; needs volumes/)")
    add_quiet_flag(parser)
    accept_negative_numbers(parser)  # --ground-plane 0 0 1 -6.4e2
    parser.set_defaults(func=run)


def _thetas(text: str) -> list[float]:
    """``"0.1,0.2"`` → [0.1, 0.2]; the range (0, 1] is checked by :class:`ramvsnet.pipeline.EvalConfig`."""
    from ramvsnet.errors import InputError

    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError("--theta", "", f"expected numbers separated by commas, got {text!r}") from None
    if not values:
        raise InputError("--theta", "", f"each θ must lie in (0, 1], got {text!r}")
    return values


def run(args: argparse.Namespace) -> int:
    from ramvsnet.pipeline import EvalConfig, evaluate

    config = EvalConfig(gt=args.gt, tau=args.tau, downsample=args.downsample, max_dist=args.max_dist,
                        obs_mask=args.obs_mask, ground_plane=args.ground_plane, alignment=args.alignment,
                        crop=args.crop, thetas=tuple(_thetas(args.theta)) if args.theta else (),
                        progress=not args.quiet)
    result = evaluate(args.run, config)
    if result.theta_ablation is not None:
        print("theta  accuracy  completeness  overall", file=sys.stderr)
        for row in result.theta_ablation:
            p = row.points
            print(f"{row.theta:<6g} {p.accuracy:<9.4f} {p.completeness:<13.4f} {p.overall:.4f}", file=sys.stderr)
    if result.depth is None:
        # the scene has other ground truth (points, mesh or SfM points) but no depth maps for the run's views
        print(f"warning: {result.scene} has no GT depth for the run's views: no depth metrics (\"depth\": {{}})",
              file=sys.stderr)
    undefined = result.undefined
    if undefined:
        # e.g. no point within --max-dist: the mean is undefined; JSON has no NaN, so it is written as null
        shown = ", ".join(undefined[:4]) + (f" and {len(undefined) - 4} more" if len(undefined) > 4 else "")
        print(f"warning: undefined (no points to average), written as null: {shown}", file=sys.stderr)
    print(result.to_json())
    return 0
