"""``ramvsnet record RUN --out FILE.rrd``: a Rerun recording of a run folder (docs/RECORDING.md)."""

from __future__ import annotations

import argparse
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ramvsnet.cli.options import add_quiet_flag
from ramvsnet.errors import InputError
from ramvsnet.io.output_path import check_output_file


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "record", help="write a Rerun recording (.rrd) of a run folder",
        description="Writes one Rerun recording of RUN (a folder from `ramvsnet infer --save-volumes`): per view "
                    "and stage the probability and distance volumes, depth, confidence and error against the "
                    "scene's GT, the region masks, the image and its camera; in world space points.ply and "
                    "mesh.ply when present. A default layout is saved in the file. Open it with "
                    "`ramvsnet replay FILE.rrd` (or the `rerun` viewer). Entity paths: docs/RECORDING.md.")
    parser.add_argument("run", type=Path, help="run folder written by `ramvsnet infer ... --save-volumes`")
    parser.add_argument("--out", type=Path, required=True, help="the .rrd file to write (refused if it exists, "
                        "unless --overwrite)")
    parser.add_argument("--only", type=int, nargs="+", metavar="ID", help="record only these reference views")
    parser.add_argument("--volume-dtype", choices=("float16", "float32"), default="float16",
                        help="precision of the probability and distance tensors (default float16: half the size)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file")
    add_quiet_flag(parser)
    parser.set_defaults(func=run)


@contextmanager
def _rerun_log_off() -> Iterator[None]:
    """Import Rerun inside this block to keep its own log lines (e.g. its file sink's two on a full disk) off stderr:
    a failed write is the command's one error line. Rerun reads RUST_LOG once, when first imported; a RUST_LOG the
    user set is kept, and the environment is restored afterwards (in-process callers, child processes)."""
    if "RUST_LOG" in os.environ:
        yield
        return
    os.environ["RUST_LOG"] = "off"
    try:
        yield
    finally:
        os.environ.pop("RUST_LOG", None)


def run(args: argparse.Namespace) -> int:
    with _rerun_log_off():
        from workbench.recording import RecordConfig, record_run

    if args.out.suffix != ".rrd":
        raise InputError(args.out, "", "the recording must end in .rrd")
    if args.out.exists() and not args.overwrite:
        raise InputError(args.out, "", "already exists; pass --overwrite to replace it")
    check_output_file(args.out, "--out")  # before any work: a path under a file, in /proc or read-only
    config = RecordConfig(views=tuple(args.only) if args.only else None, volume_dtype=args.volume_dtype,
                          progress=not args.quiet)
    summary = record_run(args.run, args.out, config)
    extras = [name for name, present in (("GT error", summary.has_truth), ("points", summary.has_points),
                                         ("mesh", summary.has_mesh)) if present]
    print(f"wrote {summary.path}: {len(summary.view_ids)} views × {summary.num_stages} stages"
          f"{' + ' + ', '.join(extras) if extras else ''}, {summary.size_bytes / 2**20:.1f} MiB in "
          f"{summary.seconds:.1f} s")
    for note in summary.notes:
        print(f"  note: {note}")
    return 0
