"""Serving a recording in Rerun's web viewer, on 127.0.0.1 unless asked otherwise.

The Python SDK's ``serve_web_viewer`` has no bind address (it listens on every interface), so the viewer is the
``rerun`` command-line binary that ships with rerun-sdk, run as a child process with ``--serve-web --bind HOST``:
it hosts the web viewer over HTTP on ``port`` and the recording over gRPC on ``grpc_port``, both on ``host`` only.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from ramvsnet.errors import InputError
from workbench.network import check_port_free, url_host
from workbench.recording.reader import check_recording

__all__ = ["DEFAULT_GRPC_PORT", "DEFAULT_PORT", "ReplayConfig", "rerun_binary", "serve_recording", "viewer_command"]

DEFAULT_PORT = 9090
DEFAULT_GRPC_PORT = 9876
_STARTUP_S = 1.0  # how long a viewer that fails to bind takes to exit


@dataclass(frozen=True)
class ReplayConfig:
    """host: the address both servers bind; port: the web viewer's HTTP port; grpc_port: the data server's."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    grpc_port: int = DEFAULT_GRPC_PORT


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


def viewer_command(path: Path, config: ReplayConfig) -> list[str]:
    """The command line of the viewer process."""
    return [str(rerun_binary()), str(path), "--serve-web", "--bind", config.host, "--port", str(config.grpc_port),
            "--web-viewer-port", str(config.port)]


def viewer_url(config: ReplayConfig) -> str:
    host = url_host(config.host)
    return f"http://{host}:{config.port}/?url=rerun%2Bhttp%3A%2F%2F{host}%3A{config.grpc_port}%2Fproxy"


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM handler: stop like Ctrl-C, so the viewer child is terminated too."""
    raise KeyboardInterrupt


def serve_recording(path: str | Path, config: ReplayConfig = ReplayConfig()) -> int:
    """Check ``path`` is a readable recording, then serve it until interrupted (Ctrl-C or SIGTERM).

    Returns:
        0 after an interrupt; the viewer's exit status if it stops by itself.

    Raises:
        InputError: the file is not a Rerun recording this SDK can read, a port is in use or invalid, the host is
            not local, or the viewer exits at start-up.
    """
    path = Path(path)
    check_recording(path)
    if config.port == config.grpc_port:
        raise InputError("--grpc-port", "", f"must differ from --port ({config.port})")
    check_port_free(config.host, config.port, "--port")
    check_port_free(config.host, config.grpc_port, "--grpc-port")
    child = subprocess.Popen(viewer_command(path, config), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             env={**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")})
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        try:
            status = child.wait(timeout=_STARTUP_S)
        except subprocess.TimeoutExpired:
            status = None
        if status is not None:
            lines = (child.stderr.read() or b"").decode(errors="replace").strip().splitlines()
            raise InputError(path, "", f"the viewer stopped at start-up (status {status}): "
                                       f"{lines[-1] if lines else 'no message'}")
        print(f"serving {path} at {viewer_url(config)} (Ctrl-C to stop)", flush=True)
        return child.wait()
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
