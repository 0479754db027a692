"""``ramvsnet view RUN [--compare RUN_B] [--host 127.0.0.1] [--port 8080]``: the live Viser workbench."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ramvsnet.errors import InputError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view", help="live Viser workbench on a run folder (θ slider, pixel curves, volume slices, A/B)",
        description="Serves an interactive 3D workbench for a run written by `ramvsnet infer --save-volumes`: "
                    "camera frustums with their images, the points coloured by RGB, confidence, error, region or "
                    "occlusion, "
                    "a θ slider that re-fuses the current view live, a click on the highlighted image plots P and S "
                    "of every stage at that pixel, hypothesis planes and signed-distance slices, per-region error "
                    "statistics, a θ-diagnostics plot (AbsRel per region against θ), downloads of the cloud, the "
                    "mesh and the current depth, and an A/B switch with --compare. A run written without "
                    "--save-volumes opens too, with the stored depth maps only (the θ slider and the volume panels "
                    "off). Open the printed URL in a browser. It listens on "
                    "127.0.0.1 only; from another machine use `ssh -L 8080:127.0.0.1:8080 HOST`, or --host 0.0.0.0 "
                    "to share it on the network.")
    parser.add_argument("run", type=Path, metavar="RUN|FILE.rrd", help="run folder of `ramvsnet infer` (with "
                        "--save-volumes for θ and the volume panels), or a recording of `ramvsnet record` whose run "
                        "folder still exists")
    parser.add_argument("--compare", type=Path, metavar="RUN_B", help="a second run of the same scene (e.g. the "
                        "casmvsnet baseline) to switch to with the A/B control")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this "
                        "machine only)")
    parser.add_argument("--port", type=int, default=8080, help="port to listen on (default 8080)")
    parser.set_defaults(func=run)


def _recorded_run_folder(path: Path) -> Path | None:
    """The run folder a recording was made from (its ``run`` property ``run_folder``), when readable and present."""
    try:
        from workbench.recording.reader import read_component

        values = read_component(path, "__properties/run", "run_folder")
        folder = Path(str(next(iter(values.values()))[0]))
    except Exception:  # any unreadable or older recording: fall back to the message below
        return None
    return folder if (folder / "run.json").is_file() else None


def _resolve_run(path: Path) -> Path:
    """``path`` itself, or for a .rrd the run folder it was recorded from (InputError when unknown or gone)."""
    if path.suffix.lower() != ".rrd":
        return path
    folder = _recorded_run_folder(path) if path.is_file() else None
    if folder is None:
        raise InputError(path, "", "is a Rerun recording whose run folder is unknown or gone; `ramvsnet view` needs "
                                   f"the run folder (ramvsnet view RUN); to browse the recording use `ramvsnet replay "
                                   f"{path}`")
    print(f"ramvsnet view: {path} was recorded from {folder}; serving that run folder")
    return folder


def run(args: argparse.Namespace) -> int:
    from workbench.viewer.app import WorkbenchApp
    from workbench.viewer.run_data import load_run_data
    from workbench.viewer.state import RunViewer

    paths = [_resolve_run(p) for p in [args.run] + ([args.compare] if args.compare is not None else [])]
    viewers = [RunViewer(load_run_data(path)) for path in paths]
    app = WorkbenchApp(viewers, host=args.host, port=args.port)
    print(f"ramvsnet view: serving {paths[0]} at {app.url}  (Ctrl-C to stop)")
    for viewer in viewers:
        if not viewer.has_volumes:
            print(f"  volume panels off: {viewer.data.volumes_note}")
    if args.host in ("127.0.0.1", "localhost"):
        print(f"  from another machine: ssh -L {app.port}:127.0.0.1:{app.port} THIS_HOST, then open "
              f"http://127.0.0.1:{app.port}")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0
