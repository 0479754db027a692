"""Serving a recording in Rerun's web viewer, on 127.0.0.1 unless asked otherwise.

The viewer is the ``rerun`` binary that ships with rerun-sdk, in two steps:

1. ``rerun --serve-web --bind HOST --port GRPC --web-viewer-port PORT`` with **no file**: it hosts the web viewer
   over HTTP and a gRPC data server, both on ``host`` only (the Python SDK's ``serve_grpc`` and
   ``serve_web_viewer`` cannot choose their address: they listen on every interface).
2. ``rerun FILE --bind HOST --port GRPC``, which finds the server already listening, streams the file's messages
   (recording and blueprint stores unchanged) into it and exits. The server keeps them for every browser that
   connects (up to ``--server-memory-limit``, set from the file's size).

Why not ``rerun FILE --serve-web`` in one process: in rerun-sdk 0.41, once a file given on the command line has been
read to its end, the server's forwarder keeps polling the finished source: the process uses 50–100 % of a core
for as long as it runs, with or without a browser (measured: 51–63 % of a core over 20 s on an idle 4-view
recording, the same from stdin; the same server started without a file: 0.0 %). Log level and memory limit change
nothing. Fed through its gRPC port instead, the idle server stays below 1 % (``tests/workbench/test_replay.py``
measures the CPU time of the process tree over 20 s).

The printed address asks for the WebGL renderer (``&renderer=webgl``): the web viewer defaults to WebGPU and
crashes at start-up in a browser without it (headless Chromium, many remote desktops); WebGL works everywhere.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from ramvsnet.errors import InputError
from workbench.network import check_port_free, url_host
from workbench.recording.reader import check_recording

_log = logging.getLogger(__name__)

__all__ = ["DEFAULT_GRPC_PORT", "DEFAULT_PORT", "ReplayConfig", "rerun_binary", "serve_recording", "server_command",
           "streamer_command", "viewer_url"]

DEFAULT_PORT = 9090
DEFAULT_GRPC_PORT = 9876
_STARTUP_S = 15.0  # the longest a viewer server may take to listen on both ports
_MIN_SERVER_MEMORY_MIB = 1024  # rerun's default --server-memory-limit (1 GiB)


@dataclass(frozen=True)
class ReplayConfig:
    """host: the address both servers bind; port: the web viewer's HTTP port; grpc_port: the data server's;
    renderer: the web viewer's renderer in the printed address (``webgl`` works without WebGPU; ``webgpu``)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    grpc_port: int = DEFAULT_GRPC_PORT
    renderer: str = "webgl"


def rerun_binary() -> Path:
    """The ``rerun`` viewer binary bundled with rerun-sdk (package ``rerun_cli``)."""
    try:
        import rerun_cli
    except ImportError:
        raise InputError("rerun-sdk", "", "the rerun viewer binary is not installed (pip install rerun-sdk)") from None
    binary = Path(rerun_cli.__file__).with_name("rerun.exe" if sys.platform.startswith("win") else "rerun")
    if not binary.is_file():
        raise InputError(binary, "", "the rerun viewer binary is missing; reinstall rerun-sdk")
    return binary


def server_memory_limit(path: Path) -> str:
    """``--server-memory-limit`` for ``path``: twice the file (its messages are kept for late browsers; beyond
    the limit Rerun drops the oldest), at least Rerun's default of 1 GiB."""
    mib = max(_MIN_SERVER_MEMORY_MIB, math.ceil(2 * path.stat().st_size / 2**20))
    return f"{mib}MiB"


def server_command(config: ReplayConfig, memory_limit: str = f"{_MIN_SERVER_MEMORY_MIB}MiB") -> list[str]:
    """The command line of the viewer server (web viewer + gRPC data server, no file: see the module docstring)."""
    return [str(rerun_binary()), "--serve-web", "--bind", config.host, "--port", str(config.grpc_port),
            "--web-viewer-port", str(config.port), "--server-memory-limit", memory_limit]


def streamer_command(path: Path, config: ReplayConfig) -> list[str]:
    """The command line that streams ``path`` into the running server and exits."""
    return [str(rerun_binary()), str(path), "--bind", config.host, "--port", str(config.grpc_port)]


def viewer_url(config: ReplayConfig) -> str:
    """The address to open: the web viewer, reading the data server, with the renderer of ``config``."""
    host = url_host(config.host if config.host not in ("0.0.0.0", "::") else "127.0.0.1")
    data = quote(f"rerun+http://{host}:{config.grpc_port}/proxy", safe="")
    return f"http://{host}:{config.port}/?url={data}&renderer={config.renderer}"


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM handler: stop like Ctrl-C, so the viewer child is terminated too."""
    raise KeyboardInterrupt


def _listening(host: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.5)
        return probe.connect_ex((host if host not in ("0.0.0.0", "::") else "127.0.0.1", port)) == 0


def _last_line(log) -> str:
    log.seek(0)
    lines = [line for line in log.read().decode(errors="replace").splitlines() if line.strip()]
    return _plain(lines[-1]) if lines else "no message"


def _plain(line: str) -> str:
    """A rerun log line without its colour codes and timestamp."""
    import re

    line = re.sub(r"\x1b\[[0-9;]*m", "", line)
    return re.sub(r"^\S+Z\s+", "", line).strip()


def _stop(child: subprocess.Popen) -> None:
    if child.poll() is None:
        child.terminate()
        try:
            child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def _wait_listening(server: subprocess.Popen, config: ReplayConfig, log, path: Path) -> None:
    deadline = time.monotonic() + _STARTUP_S
    while not (_listening(config.host, config.grpc_port) and _listening(config.host, config.port)):
        status = server.poll()
        if status is not None:
            raise InputError(path, "", f"the viewer stopped at start-up (status {status}): {_last_line(log)}")
        if time.monotonic() > deadline:
            raise InputError(path, "", f"the viewer did not listen on {config.host}:{config.port} within "
                                       f"{_STARTUP_S:.0f} s")
        time.sleep(0.1)


def _stream(path: Path, config: ReplayConfig) -> None:
    """Stream ``path`` into the server; InputError with Rerun's own line when it refuses the file."""
    env = {**os.environ, "RUST_LOG": "warn"}
    done = subprocess.run(streamer_command(path, config), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, env=env, check=False)
    lines = [_plain(line) for line in done.stderr.decode(errors="replace").splitlines()]
    errors = [line for line in lines if line.startswith("ERROR")]
    if done.returncode != 0 or errors:
        message = errors[-1] if errors else f"status {done.returncode}"
        raise InputError(path, "", f"the viewer could not load it: {message}")


def serve_recording(path: str | Path, config: ReplayConfig = ReplayConfig(),
                    on_ready: Callable[[str], None] | None = None) -> int:
    """Check ``path`` is a readable recording, then serve it until interrupted (Ctrl-C or SIGTERM).

    ``on_ready`` is called with the viewer's URL once the recording is streamed (the CLI prints it); without it, the
    URL goes to this module's logger at INFO.

    Returns:
        0 after an interrupt; the viewer's exit status if it stops by itself.

    Raises:
        InputError: the file is not a Rerun recording this SDK can read (truncated, another Rerun version: see
            :func:`workbench.recording.reader.check_recording`), a port is in use or invalid, the host is not
            local, or the viewer exits at start-up.
    """
    path = Path(path)
    check_recording(path)
    if config.port == config.grpc_port:
        raise InputError("--grpc-port", "", f"must differ from --port ({config.port})")
    check_port_free(config.host, config.port, "--port")
    check_port_free(config.host, config.grpc_port, "--grpc-port")
    env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")}
    with tempfile.TemporaryFile() as log:  # a file, not a pipe: a chatty viewer can never block on a full pipe
        server = subprocess.Popen(server_command(config, server_memory_limit(path)), stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=log, env=env)
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            _wait_listening(server, config, log, path)
            _stream(path, config)
            url = viewer_url(config)
            if on_ready is not None:
                on_ready(url)
            else:
                _log.info(f"serving {path} at {url}")
            return server.wait()
        except KeyboardInterrupt:
            return 0
        finally:
            signal.signal(signal.SIGTERM, previous)
            _stop(server)
