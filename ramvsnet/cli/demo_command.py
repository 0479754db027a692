"""``ramvsnet demo``: the bundled scene through both models, fusion, meshing, evaluation, recording, then the app.

Each step is the same subcommand a user would run (``infer``, ``fuse``, ``mesh``, ``eval``, ``record``), so the demo
shows the real pipeline, and a failing step reports its own one-line error.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ramvsnet.errors import InputError

MODELS = ("ramvsnet", "casmvsnet")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo", help="bundled scene → infer (both models) → fuse → mesh → eval → record → live workbench",
        description="Writes the bundled demo scene (9 synthetic views of 256×320 with ground truth), runs RA-MVSNet "
                    "and the CasMVSNet baseline on it with the bundled weights, fuses point clouds, extracts "
                    "meshes (RA-MVSNet's from its predicted distances, CasMVSNet's from its depth maps through "
                    "the same integrator), evaluates both against the ground truth, records both runs for Rerun, "
                    "prints the comparison and serves the live workbench with an A/B switch between the two runs.")
    parser.add_argument("--out", type=Path, default=Path("demo_run"), help="folder for the scene, the runs and "
                        "the recordings (default ./demo_run); reused runs are replaced")
    parser.add_argument("--no-serve", action="store_true", help="stop after writing everything")
    parser.add_argument("--host", default="127.0.0.1", help="address the workbench listens on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8080, help="workbench port (default 8080)")
    parser.set_defaults(func=run)


def _step(argv: list[str]) -> None:
    from ramvsnet.cli import main

    print(f"$ ramvsnet {' '.join(argv)}", flush=True)
    if main(argv) != 0:
        raise InputError(f"ramvsnet {argv[0]}", "", "failed (its error is printed above)")


def _summary(out: Path) -> str:
    """The two runs' headline metrics as a table."""
    nan = float("nan")
    lines = [f"{'model':<10} {'AbsRel':>7} {'<1%':>6} {'<2%':>6} {'AbsRel boundary':>16} {'AbsRel textureless':>19} "
             f"{'AbsRel other':>13} {'points overall':>15} {'mesh overall':>12}"]
    for model in MODELS:
        metrics = json.loads((out / model / "metrics.json").read_text())
        depth = metrics.get("depth", {})
        region = {name: depth.get(name, {}).get("abs_rel", nan) for name in ("boundary", "textureless", "other")}
        all_ = depth.get("all", {})
        lines.append(
            f"{model:<10} {all_.get('abs_rel', nan):>7.4f} {all_.get('within_1pct', nan):>6.3f} "
            f"{all_.get('within_2pct', nan):>6.3f} {region['boundary']:>16.4f} {region['textureless']:>19.4f} "
            f"{region['other']:>13.4f} {metrics.get('points_dtu', {}).get('overall', nan):>12.3f} mm "
            f"{metrics.get('mesh', {}).get('overall', nan):>9.3f} mm")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from ramvsnet.inference.bundled import bundled_weights
    from ramvsnet.io.output_path import check_output_folder
    from ramvsnet.samples import write_demo_scene

    check_output_folder(args.out, "--out")  # before any work: nothing is written under a bad --out
    for model in MODELS:
        bundled_weights(model)  # fail early, before any work, when an installation lacks them
    if args.no_serve:
        if not 0 <= args.port < 65536:
            raise InputError("--port", "", f"{args.port} is not a port number (0–65535)")
    else:
        from workbench.network import check_port_free

        # the workbench starts only after minutes of work: a bad --host or --port must fail now, not then
        check_port_free(args.host, args.port)
    start = time.perf_counter()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    scene = write_demo_scene(out / "scene", repair=True)  # a damaged copy from an earlier demo is rewritten
    for model in MODELS:
        run_dir = out / model
        _step(["infer", str(scene), "--out", str(run_dir), "--model", model, "--save-volumes", "--overwrite"])
        _step(["fuse", str(run_dir), "--quiet"])
        # RA-MVSNet's mesh from its predicted distances; CasMVSNet has none, so its depth maps go through the same
        # integrator, and the two meshes differ only in where each view puts the surface
        _step(["mesh", str(run_dir), "--quiet", *(["--distance", "depth"] if model == "casmvsnet" else [])])
        print(f"$ ramvsnet eval {run_dir} > {run_dir / 'metrics.json'}", flush=True)
        _quiet_eval(run_dir)
        _step(["record", str(run_dir), "--out", str(out / f"{model}.rrd"), "--overwrite"])
    print()
    print(_summary(out))
    print(f"\ndemo written to {out} in {time.perf_counter() - start:.0f} s: scene/, ramvsnet/, casmvsnet/, "
          "ramvsnet.rrd, casmvsnet.rrd")
    print(f"  replay a recording:  ramvsnet replay {out / 'ramvsnet.rrd'}")
    if args.no_serve:
        print(f"  live workbench:      ramvsnet view {out / 'ramvsnet'} --compare {out / 'casmvsnet'}")
        return 0
    _step(["view", str(out / "ramvsnet"), "--compare", str(out / "casmvsnet"), "--host", args.host,
           "--port", str(args.port)])
    return 0


def _quiet_eval(run_dir: Path) -> None:
    """``ramvsnet eval`` with its JSON kept in RUN/metrics.json instead of the terminal."""
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        from ramvsnet.cli import main

        status = main(["eval", str(run_dir)])
    if status != 0:
        raise InputError("ramvsnet eval", "", "failed (its error is printed above)")
