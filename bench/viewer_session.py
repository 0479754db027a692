"""A ``ramvsnet view`` subprocess driven over its websocket, for the benchmarks that time the viewer
(``bench/large_view.py``, ``bench/commands.py``): the process and what it printed, the wire client, waiting for a
message, reading markdown and point clouds from messages, and the peak memory of the process tree."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

__all__ = ["ViewerProcess", "connect", "free_port", "is_cloud", "markdown_text", "point_count", "process_tree",
           "tree_peak_rss_mb", "wait_for_message"]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def process_tree(pid: int) -> list[int]:
    """The process and its descendants (from /proc/<pid>/task/*/children)."""
    out, index = [pid], 0
    while index < len(out):
        for task in Path(f"/proc/{out[index]}/task").glob("*"):
            try:
                out.extend(int(child) for child in (task / "children").read_text().split())
            except OSError:
                pass
        index += 1
    return out


def tree_peak_rss_mb(pid: int) -> float | None:
    """Sum of VmHWM (peak resident set) over the process tree, MiB; None when /proc has none."""
    total, found = 0, False
    for member in process_tree(pid):
        try:
            for line in Path(f"/proc/{member}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    total += int(line.split()[1])
                    found = True
        except OSError:
            pass
    return total / 1024 if found else None


def markdown_text(message) -> str:
    """The markdown text a message sets (a new markdown element, or an update of one), else ''. viser 1.1.1 names
    the property ``_markdown``; earlier 1.x releases ``markdown_text``."""
    if message.type == "GuiMarkdownMessage":
        fields = message.fields["props"]
    elif message.type == "GuiUpdateMessage":
        fields = message.fields.get("updates", {})
    else:
        return ""
    return str(fields.get("_markdown", fields.get("markdown_text", "")))


def is_cloud(name: str):
    return lambda m: m.type == "PointCloudMessage" and m.fields["name"] == name


def point_count(message) -> int:
    return int(np.asarray(message.fields["props"]["points"]).size // 3)


class ViewerProcess:
    """A ``ramvsnet view`` subprocess and the output it printed (with arrival times)."""

    def __init__(self, run_dir: Path, port: int) -> None:
        script = Path(sys.executable).parent / "ramvsnet"
        command = [str(script)] if script.is_file() else [sys.executable, "-m", "ramvsnet"]
        self.lines: list[tuple[float, str]] = []
        self.start = time.perf_counter()
        self.process = subprocess.Popen(command + ["view", str(run_dir), "--host", "127.0.0.1", "--port", str(port)],
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                        env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append((time.perf_counter(), line.rstrip()))

    def line_time(self, text: str) -> float | None:
        return next((t for t, line in self.lines if text in line), None)

    def check_alive(self) -> None:
        if self.process.poll() is not None:
            tail = "\n".join(line for _, line in self.lines[-20:])
            raise RuntimeError(f"ramvsnet view exited with {self.process.returncode}:\n{tail}")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)  # the command stops on Ctrl-C
            try:
                self.process.wait(20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._reader.join(5)


def connect(viewer: ViewerProcess, url: str, timeout: float):
    from workbench.viewer.wire import WireClient

    deadline = time.perf_counter() + timeout
    while True:
        viewer.check_alive()
        try:
            return WireClient(url, open_timeout=5.0)
        except Exception:  # not listening yet (refused, reset, handshake cut short)
            if time.perf_counter() > deadline:
                raise
            time.sleep(0.05)


def wait_for_message(client, predicate, timeout: float, what: str):
    message = client.wait_for(predicate, timeout)
    if message is None:
        raise RuntimeError(f"no {what} within {timeout:.0f} s")
    return message
