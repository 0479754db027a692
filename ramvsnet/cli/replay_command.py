"""``ramvsnet replay FILE.rrd``: Rerun's web viewer on a recording, on 127.0.0.1."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay", help="open a recording (.rrd) in Rerun's web viewer",
        description="Serves FILE.rrd (from `ramvsnet record` or training) in Rerun's web viewer: open the printed "
                    "address in a browser. Both the viewer (--port) and its data server (--grpc-port) listen on "
                    "--host only, 127.0.0.1 by default; from another machine use an SSH tunnel "
                    "(ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 HOST). Ctrl-C stops it.")
    parser.add_argument("recording", type=Path, help="a .rrd file")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; 0.0.0.0 "
                        "exposes the viewer to your network)")
    parser.add_argument("--port", type=int, default=9090, help="web viewer HTTP port (default 9090)")
    parser.add_argument("--grpc-port", type=int, default=9876, help="data (gRPC) port the viewer reads the "
                        "recording from (default 9876)")
    parser.set_defaults(func=run)


def _check_host(host: str) -> None:
    """InputError naming ``--host`` unless ``host`` is an address of this machine (checked before the ports, whose
    check would otherwise blame ``--port`` for an address that cannot be bound at all)."""
    from workbench.network import check_port_free

    check_port_free(host, 0, "--host")


def run(args: argparse.Namespace) -> int:
    from workbench.replay import ReplayConfig, serve_recording

    _check_host(args.host)

    def announce(url: str) -> None:
        print(f"serving {args.recording} at {url} (Ctrl-C to stop)", flush=True)

    return serve_recording(args.recording, ReplayConfig(host=args.host, port=args.port, grpc_port=args.grpc_port),
                           on_ready=announce)
