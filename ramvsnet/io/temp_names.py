"""Temporary outputs named after their writer, so that the leftovers of a killed writer can be swept.

Every temporary file or folder a command writes next to an output (``RUN.tmp-…``, ``.ramvsnet-staging-…``) is named
``<prefix><pid>-<host>-<random>``: the writer's process id and a short tag of its host name. A SIGTERM or Ctrl-C
removes them (the command line turns SIGTERM into an interrupt, and the writers clean up on any exception); a
SIGKILL or a power loss leaves them behind. The next writer of the same output sweeps those whose process no longer
runs on this host (:func:`sweep_stale`). Names without a pid (older versions) and those of other hosts are left
alone: their owner cannot be told from here.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import socket
from pathlib import Path

__all__ = ["is_stale", "owned_prefix", "pid_running", "sweep_stale"]

_OWNER = re.compile(r"^(\d{1,10})-([0-9a-f]{8})-")


def _host_tag() -> str:
    return hashlib.sha1(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]


def owned_prefix(prefix: str) -> str:
    """``prefix`` followed by this process's ``<pid>-<host>-``: the prefix to give ``tempfile.mkdtemp``/``mkstemp``."""
    return f"{prefix}{os.getpid()}-{_host_tag()}-"


def pid_running(pid: int) -> bool:
    """True when a process ``pid`` runs on this machine (of any user)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    except (OSError, OverflowError, ValueError):
        return False
    return True


def is_stale(name: str, prefix: str, suffix: str = "") -> bool:
    """True when ``name`` is ``<prefix><pid>-<host>-*<suffix>`` of this host and process ``pid`` no longer runs."""
    if not (name.startswith(prefix) and name.endswith(suffix)):
        return False
    match = _OWNER.match(name[len(prefix):])
    if match is None or match.group(2) != _host_tag():
        return False
    pid = int(match.group(1))
    return pid != os.getpid() and not pid_running(pid)


def sweep_stale(folder: str | Path, prefix: str, suffix: str = "") -> list[Path]:
    """Remove the entries ``<prefix><pid>-<host>-*<suffix>`` of ``folder`` whose writer is gone; return them.

    Only entries of this host whose pid no longer runs are removed (files, or folders with everything in them).
    A folder that cannot be listed is left alone (the write that follows reports the problem).
    """
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not is_stale(entry.name, prefix, suffix):
            continue
        path = Path(entry.path)
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        except OSError:
            continue
        removed.append(path)
    return removed
