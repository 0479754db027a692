"""``ramvsnet infer SCENE --out RUN``: per-view depth, confidence and (optionally) volumes."""

from __future__ import annotations

import argparse
from pathlib import Path

from ramvsnet.devices import device_help
from ramvsnet.inference.config import UPSCALE_REGIONS
from ramvsnet.models.config import FUSION_FALLBACKS, FUSION_STAGES


def _bundled_theta_note() -> str:
    """``"; the bundled RA-MVSNet weights': 1"`` from the bundled file's header (no torch import), or ``""``."""
    import json
    import struct

    from ramvsnet.inference.bundled import bundled_weights

    try:
        with open(bundled_weights("ramvsnet"), "rb") as f:
            (length,) = struct.unpack("<Q", f.read(8))
            header = json.loads(f.read(min(length, 1 << 20)))
        theta = float(json.loads(header["__metadata__"]["config"])["theta"])
    except Exception:  # no bundled weights, or a damaged file: the help text just leaves the value out
        return ""
    return f"; the bundled RA-MVSNet weights': {theta:g}"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "infer", help="depth and confidence for every view of a scene folder",
        description="Runs RA-MVSNet (or the CasMVSNet baseline) on every reference view of SCENE and writes a run "
                    "folder: depth/, confidence/, cams/, images/, pair.txt, run.json and with --save-volumes the "
                    "per-stage probability, distance and hypothesis volumes.")
    parser.add_argument("scene", type=Path, help="scene folder (images/, cams/, pair.txt; see docs/FOLDERS.md)")
    parser.add_argument("--out", type=Path, required=True, help="run folder to write, outside the scene folder "
                        "(refused if it exists, unless --overwrite; RUN.lock next to it keeps a second infer from "
                        "writing it meanwhile)")
    parser.add_argument("--model", choices=("ramvsnet", "casmvsnet"),
                        help="which network; its bundled weights are used unless --weights, whose own model it must "
                             "then be (default: the weights' model, ramvsnet without --weights)")
    parser.add_argument("--weights", type=Path, help="a .safetensors file written by `ramvsnet train` or "
                        "`ramvsnet import cascade-stereo`")
    parser.add_argument("--views", type=int, default=5, help="views per reference view, itself included (default 5)")
    parser.add_argument("--theta", type=float, help="fusion threshold on |S| in (0, 1]; RA-MVSNet only, casmvsnet "
                        f"has no θ-fusion (default: the weights' own{_bundled_theta_note()})")
    parser.add_argument("--fusion-stages", choices=FUSION_STAGES, help="θ-fuse every stage or only the last "
                        "(default: the model's)")
    parser.add_argument("--fusion-fallback", choices=FUSION_FALLBACKS,
                        help="where θ keeps (almost) no probability: 'all' planes (the expectation) or 'drop' the "
                             "pixel (no depth, confidence 0: Algorithm 1 read literally); default: the model's")
    parser.add_argument("--min-kept-mass", type=float, metavar="EPS",
                        help="guarded θ-fusion: apply the fallback where the kept planes hold at most EPS of the "
                             "probability (default: the model's, 0)")
    parser.add_argument("--planes", metavar="N1,N2,N3",
                        help="hypothesis planes per stage (each 2-256; default: the trained N2, N3 and an N1 that "
                             "keeps the stage-1 epipolar step (pixels from plane to plane in the best source view) "
                             "the weights were trained at, never fewer than trained, at most 256; see "
                             "ramvsnet/inference/planes.py)")
    parser.add_argument("--max-size", type=int, help="resize so the longer image side is at most this many pixels")
    parser.add_argument("--upscale", type=int, default=1, metavar="F",
                        help="run the network on the images enlarged F times (1-4) and keep every F-th pixel of "
                             "its outputs: the same depth-map size, thinner boundary halos, about F² the time and "
                             "memory (default 1)")
    parser.add_argument("--upscale-at", choices=UPSCALE_REGIONS, default="all",
                        help="where the enlarged forward's depth is kept: 'all' pixels, or only near the plain "
                             "forward's depth edges ('edges': both forwards run, about F²+1 the time; default all)")
    parser.add_argument("--save-volumes", action="store_true", help="write volumes/<id>.npz (float16) for the "
                        "workbench, re-fusion with another θ and SDF meshing")
    parser.add_argument("--stage-memory-mb", type=float, metavar="MB",
                        help="compute a stage whose cost volume, U-Net and heads would take more than MB MiB in row "
                             "tiles with halos: the same depths in less memory, slower (default: no limit)")
    parser.add_argument("--precision", choices=("auto", "bf16", "fp32"), default="auto",
                        help="auto: bf16 convolutions on CPUs with native bf16, else fp32 (default auto)")
    parser.add_argument("--device", default="auto", help=device_help())
    parser.add_argument("--only", type=int, nargs="+", metavar="ID", help="run only these reference views (each "
                        "once)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing run folder (one written by "
                        "infer, or an empty folder; any other folder is refused)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ramvsnet.inference.planes import parse_planes
    from ramvsnet.pipeline import InferConfig, infer

    config = InferConfig(model=args.model, weights=args.weights, num_views=args.views, theta=args.theta,
                         fusion_stages=args.fusion_stages, fusion_fallback=args.fusion_fallback,
                         min_kept_mass=args.min_kept_mass,
                         planes=parse_planes(args.planes) if args.planes is not None else None,
                         max_size=args.max_size, save_volumes=args.save_volumes, precision=args.precision,
                         stage_memory_mb=args.stage_memory_mb, upscale=args.upscale, upscale_at=args.upscale_at,
                         device=args.device, views=tuple(args.only) if args.only else None,
                         overwrite=args.overwrite, progress=not args.quiet)
    info = infer(args.scene, args.out, config).info
    network = f", network at {info.upscale}×" if info.upscale > 1 else ""
    network += " at depth edges, 1× elsewhere" if info.upscale_at == "edges" else ""
    print(f"wrote {args.out}: {len(info.view_ids)} views at {info.size[0]}×{info.size[1]}{network}, "
          f"{info.timings_s['forward_s_per_view']:.2f} s per view ({info.precision})")
    return 0
