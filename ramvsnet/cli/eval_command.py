"""``ramvsnet eval RUN [--gt SCENE]``: depth, point-cloud and mesh metrics; JSON on stdout and RUN/metrics.json."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np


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
    parser.set_defaults(func=run)


def _thetas(text: str) -> list[float]:
    from ramvsnet.errors import InputError

    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise InputError("--theta", "", f"expected numbers separated by commas, got {text!r}") from None
    if not values or any(not 0 < v <= 1 for v in values):
        raise InputError("--theta", "", f"each θ must lie in (0, 1], got {text!r}")
    return values


def check_options(args: argparse.Namespace) -> None:
    """Refuse impossible numeric options before any file is read (written so that NaN fails every test).

    Raises:
        InputError: ``--tau`` or ``--max-dist`` not finite and > 0, ``--downsample`` not finite and ≥ 0,
            ``--ground-plane`` with a non-finite number or a zero normal (A, B, C).
    """
    import math

    from ramvsnet.errors import InputError

    for option, value in (("--tau", args.tau), ("--max-dist", args.max_dist)):
        if not (math.isfinite(value) and value > 0):
            raise InputError(option, "", f"must be a finite distance > 0 (scene units), got {value:g}")
    if not (math.isfinite(args.downsample) and args.downsample >= 0):
        raise InputError("--downsample", "", f"must be a finite voxel size ≥ 0 (scene units), got "
                                             f"{args.downsample:g}")
    if args.ground_plane is not None:
        plane = np.asarray(args.ground_plane, dtype=np.float64)
        if not np.all(np.isfinite(plane)):
            raise InputError("--ground-plane", "", f"A B C D must be finite numbers, got "
                                                   f"{' '.join(f'{v:g}' for v in plane)}")
        if not np.any(plane[:3]):
            raise InputError("--ground-plane", "", "the normal (A, B, C) must not be zero")


def read_alignment(path: Path) -> np.ndarray:
    """A Tanks and Temples alignment: a 4×4 similarity transform in a text file.

    Raises:
        InputError: naming the file: not 16 numbers, a non-finite entry, a last row other than ``0 0 0 1``, or a
            all-zero matrix or a singular 3×3 part.
    """
    import warnings

    from ramvsnet.errors import InputError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns on an empty file; the size check below says it
            values = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except (OSError, ValueError, UnicodeDecodeError) as error:
        raise InputError(path, "", f"expected a 4×4 matrix ({error})") from None
    if values.size != 16:
        raise InputError(path, "", f"expected a 4×4 matrix (16 numbers), got {values.size}")
    matrix = values.reshape(4, 4)
    if not np.all(np.isfinite(matrix)):
        raise InputError(path, "matrix", "contains NaN or infinite values")
    if not np.any(matrix):
        raise InputError(path, "matrix", "is all zero; not a similarity transform")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise InputError(path, "row 4", f"must be '0 0 0 1', got '{' '.join(f'{v:g}' for v in matrix[3])}'")
    rot = matrix[:3, :3]
    if abs(np.linalg.det(rot)) <= 1e-12 * max(float(np.abs(rot).max()), 1e-300) ** 3:
        raise InputError(path, "matrix", "the 3×3 part is singular; not a similarity transform")
    return matrix


def _finite_or_none(value):
    """``value`` with every non-finite float replaced by None (JSON null), and the dotted keys of those floats."""
    replaced: list[str] = []

    def walk(item, key: str):
        if isinstance(item, float) and not np.isfinite(item):
            replaced.append(key)
            return None
        if isinstance(item, dict):
            return {k: walk(v, f"{key}.{k}" if key else str(k)) for k, v in item.items()}
        if isinstance(item, (list, tuple)):
            return [walk(v, f"{key}[{i}]") for i, v in enumerate(item)]
        return item

    return walk(value, ""), replaced


def _check_frame(gt: np.ndarray, views, source: Path) -> None:
    """InputError when almost no GT point lies in front of any camera inside its image (another unit/frame)."""
    from ramvsnet.errors import InputError

    sample = gt[:: max(1, len(gt) // 20000)]
    seen = np.zeros(len(sample), dtype=bool)
    h, w = views.depths.shape[1:]
    for k, e in zip(views.intrinsics, views.extrinsics):
        cam = sample @ e[:3, :3].T + e[:3, 3]
        z = cam[:, 2]
        pix = cam @ k.T
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = pix[:, 0] / z, pix[:, 1] / z
        seen |= (z > 0) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    if seen.mean() < 0.01:
        raise InputError(source, "", f"only {seen.mean():.1%} of the GT points lie inside any camera's view; "
                                     "is it in another unit or frame?")


def _depth_section(run_folder, scene) -> dict:
    from ramvsnet.evaluation.run_depth import run_depth_metrics

    metrics = run_depth_metrics([(run_folder, scene)])
    return {} if metrics is None else metrics.as_dict()


def _sfm_section(run_folder, scene) -> dict | None:
    """Depth at the scene's SfM points (``import colmap`` scenes: ``SCENE/sfm/``); None without them."""
    from ramvsnet.evaluation.sfm_metrics import has_sfm_points, sfm_depth_metrics

    if not has_sfm_points(scene.root):
        return None
    metrics = sfm_depth_metrics([(run_folder, scene)])
    return None if metrics is None else asdict(metrics)


def run(args: argparse.Namespace) -> int:
    from ramvsnet.cli.fuse_command import short_warnings
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.errors import InputError
    from ramvsnet.evaluation.mesh_metrics import mesh_metrics
    from ramvsnet.evaluation.point_metrics import (
        dtu_metrics,
        read_crop_volume,
        read_observability_mask,
        tanks_metrics,
    )
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.io.atomic import atomic_path
    from ramvsnet.pointcloud.fusion import fuse_views
    from ramvsnet.pointcloud.ply import read_points
    from ramvsnet.pointcloud.refusion import refuse_view
    from ramvsnet.pointcloud.run_views import load_run_views

    short_warnings()
    check_options(args)
    alignment = read_alignment(args.alignment) if args.alignment is not None else None
    obs = read_observability_mask(args.obs_mask) if args.obs_mask is not None else None
    run_folder = RunFolder.open(args.run)
    info = run_folder.info()
    thetas = _thetas(args.theta) if args.theta else []
    gt_root = args.gt if args.gt is not None else Path(info.scene)
    if not str(gt_root):
        raise InputError(run_folder.root / "run.json", "scene", "no scene recorded; pass --gt SCENE")
    scene = load_scene_folder(gt_root)
    views = load_run_views(run_folder)
    plane = None if args.ground_plane is None else np.asarray(args.ground_plane, dtype=np.float64)
    crop = read_crop_volume(args.crop) if args.crop is not None else None

    metrics: dict = {"run": str(run_folder.root), "scene": str(gt_root), "depth": _depth_section(run_folder, scene)}
    sfm = _sfm_section(run_folder, scene)
    if sfm is not None:
        metrics["sfm"] = sfm
    gt_points = read_points(scene.gt_points_path) if scene.gt_points_path is not None else None
    if gt_points is not None:
        _check_frame(gt_points, views, scene.gt_points_path)
    if gt_points is not None and run_folder.points_path.is_file():
        pred = read_points(run_folder.points_path)
        metrics["points_dtu"] = asdict(dtu_metrics(pred, gt_points, obs, plane, args.downsample, args.max_dist))
        metrics["points_tanks"] = asdict(tanks_metrics(pred, gt_points, args.tau, alignment=alignment, crop=crop))
    if scene.gt_mesh_path is not None:
        import trimesh

        gt_mesh = trimesh.load(scene.gt_mesh_path, process=False)
        for name in ("mesh.ply", "mesh_tsdf.ply"):
            path = run_folder.root / name
            if path.is_file():
                pred_mesh = trimesh.load(path, process=False)
                metrics[name.replace(".ply", "")] = asdict(mesh_metrics(
                    np.asarray(pred_mesh.vertices), np.asarray(pred_mesh.faces), np.asarray(gt_mesh.vertices),
                    np.asarray(gt_mesh.faces), max_dist=args.max_dist))
    if thetas:
        if gt_points is None:
            raise InputError(gt_root, "gt/points.ply", "the θ ablation needs GT points")
        rows = []
        for theta in thetas:
            refused = load_run_views(run_folder, lambda view, t=theta: refuse_view(run_folder, view, t))
            cloud = fuse_views(refused)
            row = asdict(dtu_metrics(cloud.points.astype(np.float64), gt_points, obs, plane, args.downsample,
                                     args.max_dist))
            rows.append({"theta": theta, **row})
        metrics["theta_ablation"] = rows
        print("theta  accuracy  completeness  overall", file=sys.stderr)
        for row in rows:
            print(f"{row['theta']:<6g} {row['accuracy']:<9.4f} {row['completeness']:<13.4f} {row['overall']:.4f}",
                  file=sys.stderr)
    metrics, undefined = _finite_or_none(metrics)
    if undefined:
        # e.g. no point within --max-dist: the mean is undefined; JSON has no NaN, so it is written as null
        shown = ", ".join(undefined[:4]) + (f" and {len(undefined) - 4} more" if len(undefined) > 4 else "")
        print(f"warning: undefined (no points to average), written as null: {shown}", file=sys.stderr)
    text = json.dumps(metrics, indent=2, allow_nan=False)
    with atomic_path(run_folder.metrics_path) as tmp:
        tmp.write_text(text + "\n")
    print(text)
    return 0
