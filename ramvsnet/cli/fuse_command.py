"""``ramvsnet fuse RUN``: fuse the run's depth maps into RUN/points.ply."""

from __future__ import annotations

import argparse
import math
import warnings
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


def short_warnings() -> None:
    """Print warnings as one line: ``warning: <message>``."""
    warnings.formatwarning = lambda message, *args, **kwargs: f"warning: {message}\n"  # type: ignore[assignment]


def check_options(args: argparse.Namespace) -> None:
    from ramvsnet.errors import InputError

    # written so that NaN fails every test (a comparison with NaN is False)
    if args.theta is not None and not 0 < args.theta <= 1:
        raise InputError("--theta", "", f"must lie in (0, 1], got {args.theta:g}")
    if not 0 <= args.conf <= 1:
        raise InputError("--conf", "", f"must lie in [0, 1], got {args.conf:g}")
    for name in ("min_views", "sources"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')}", "", "must be ≥ 1")
    for name in ("reproj", "rel_depth"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"--{name.replace('_', '-')}", "", f"must be a finite number > 0, got {value:g}")


def run(args: argparse.Namespace) -> int:
    from ramvsnet.errors import InputError
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.pointcloud.fusion import FusionConfig, fuse_views
    from ramvsnet.pointcloud.ply import write_points
    from ramvsnet.pointcloud.refusion import refuse_view
    from ramvsnet.pointcloud.run_views import load_run_views

    short_warnings()
    check_options(args)
    run_folder = RunFolder.open(args.run)
    depth_of = None if args.theta is None else (lambda view: refuse_view(run_folder, view, args.theta))
    views = load_run_views(run_folder, depth_of)
    config = FusionConfig(min_confidence=args.conf, num_sources=args.sources, dynamic=args.dynamic,
                          min_views=args.min_views, max_reproj_px=args.reproj, max_rel_depth=args.rel_depth)
    cloud = fuse_views(views, config, progress=not args.quiet)
    if len(cloud.points) == 0:
        raise InputError(run_folder.root, "points", "no pixel passed the photometric and geometric checks; "
                                                    "lower --conf or --min-views, or check the cams")
    write_points(run_folder.points_path, cloud.points, cloud.colors)
    print(f"wrote {run_folder.points_path}: {len(cloud.points)} points from {len(views.view_ids)} views")
    return 0
