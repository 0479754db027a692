"""``ramvsnet view RUN [--compare RUN_B] [--host 127.0.0.1] [--port 8080]``: the live Viser workbench."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ramvsnet.errors import InputError

if TYPE_CHECKING:
    from ramvsnet.inference.run_folder import RunInfo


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


def _views_text(views: list[int]) -> str:
    """A list of view ids in words, shortened past a few."""
    shown = ", ".join(map(str, views[:6]))
    return f"{len(views)} views ({shown}{', ...' if len(views) > 6 else ''})"


def _differences(a: RunInfo, b: RunInfo) -> list[str]:
    """What makes run B (``--compare``) another scene than run A: the scene folder (when both runs name one), the
    map size, the reference views; empty when they agree."""
    found = []
    if a.scene and b.scene and os.path.realpath(a.scene) != os.path.realpath(b.scene):
        found.append(f"scene {b.scene}, not {a.scene}")
    if tuple(a.size) != tuple(b.size):
        found.append(f"size {b.size[0]}×{b.size[1]}, not {a.size[0]}×{a.size[1]}")
    if sorted(a.view_ids) != sorted(b.view_ids):
        found.append(f"{_views_text(sorted(b.view_ids))}, not {_views_text(sorted(a.view_ids))}")
    return found


def _check_same_scene(first: Path, second: Path) -> None:
    """``--compare`` needs a second run of the same scene: same run.json ``scene``, ``size`` and view ids."""
    from ramvsnet.inference.run_folder import RunFolder

    found = _differences(RunFolder.open(first).info(), RunFolder.open(second).info())
    if found:
        raise InputError("--compare", "", f"{second} is not a run of the same scene as {first}: it has "
                                          f"{'; '.join(found)}")


def run(args: argparse.Namespace) -> int:
    from workbench.viewer.app import WorkbenchApp
    from workbench.viewer.run_data import load_run_data
    from workbench.viewer.state import RunViewer

    paths = [_resolve_run(p) for p in [args.run] + ([args.compare] if args.compare is not None else [])]
    if len(paths) == 2:
        _check_same_scene(*paths)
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
