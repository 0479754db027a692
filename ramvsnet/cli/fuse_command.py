"""``ramvsnet fuse RUN``: fuse the run's depth maps into RUN/points.ply."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "fuse", help="fuse a run's depth maps into a coloured point cloud",
        description="Keeps pixels with confidence ≥ --conf that at least --min-views source views confirm "
                    "(round-trip reprojection < --reproj px and relative depth difference < --rel-depth), or with "
                    "--dynamic the D2HC-RMVSNet ladder of levels; averages the agreeing depths and writes "
                    "RUN/points.ply. With --theta, each view's depth is first re-fused from RUN/volumes/.")
    parser.add_argument("run", type=Path, help="run folder written by `ramvsnet infer`")
    parser.add_argument("--theta", type=float, help="re-fuse depths with this θ in (0, 1] from the cached volumes "
                        "(needs `ramvsnet infer --save-volumes`)")
    parser.add_argument("--conf", type=float, default=0.5, help="photometric confidence threshold (default 0.5)")
    parser.add_argument("--min-views", type=int, default=3, help="source views that must agree (default 3)")
    parser.add_argument("--reproj", type=float, default=1.0, help="max reprojection error, pixels (default 1)")
    parser.add_argument("--rel-depth", type=float, default=0.01, help="max relative depth difference (default 0.01)")
    parser.add_argument("--sources", type=int, default=10, help="source views checked per view (default 10)")
    parser.add_argument("--dynamic", action="store_true", help="dynamic consistency (levels i = 2..10: i views "
                        "within i/4 px and i/1300) instead of the single static level")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ramvsnet.pipeline import FuseConfig, fuse

    config = FuseConfig(theta=args.theta, min_confidence=args.conf, min_views=args.min_views,
                        max_reproj_px=args.reproj, max_rel_depth=args.rel_depth, num_sources=args.sources,
                        dynamic=args.dynamic, progress=not args.quiet)
    result = fuse(args.run, config)
    print(f"wrote {result.path}: {len(result.cloud.points)} points from {len(result.view_ids)} views")
    return 0
