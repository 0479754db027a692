"""One writer per output: an exclusive lock file ``OUT.lock`` next to the output ``OUT``.

Two commands writing the same output at once would both succeed and one result would be lost (the later rename
wins). :func:`output_lock` makes the second one fail at its start with one line instead. The lock is a file
created with ``O_CREAT | O_EXCL`` (atomic on local file systems) holding ``<pid> <host>``; it is removed when the
block ends, also on an exception. A lock left behind by a killed process (SIGKILL, power loss) is stale when its
pid no longer runs on this host; it is then removed and taken over. A lock of another host, or one whose content
cannot be read yet (its writer is between creating and filling it), counts as held.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ramvsnet.errors import InputError
from ramvsnet.io.temp_names import pid_running

__all__ = ["lock_path", "output_lock"]


def lock_path(out: str | Path) -> Path:
    """``OUT.lock``: the lock file of output ``out`` (a sibling, so that replacing ``out`` never touches it)."""
    out = Path(out)
    return out.with_name(out.name + ".lock")


def _holder(path: Path) -> tuple[int, str] | None:
    """(pid, host) written in the lock file, or None when it is empty, unreadable or gone."""
    try:
        fields = path.read_text(encoding="utf-8").split()
        return int(fields[0]), fields[1] if len(fields) > 1 else ""
    except (OSError, ValueError, IndexError, UnicodeDecodeError):
        return None


def _create(path: Path) -> bool:
    """Create the lock file exclusively; False when it exists already."""
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w", encoding="utf-8") as file:
        file.write(f"{os.getpid()} {socket.gethostname()}\n")
    return True


@contextmanager
def output_lock(out: str | Path, option: str = "--out") -> Iterator[Path]:
    """Hold ``OUT.lock`` for the block: no other ramvsnet process writes ``out`` meanwhile.

    Args:
        out: the output file or folder about to be written (its parent is created if needed).
        option: the option that named ``out``, for the message when the parent cannot be created.

    Yields:
        The lock file path.

    Raises:
        InputError: naming ``out``: another live process holds the lock (with its pid and the lock file to
            remove if that is wrong), or the lock cannot be created (read-only folder, parent is a file).
    """
    out = Path(out)
    path = lock_path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        taken = _create(path)
        if not taken:
            holder = _holder(path)
            host = socket.gethostname()
            if holder is not None and holder[1] in ("", host) and not pid_running(holder[0]):
                # stale: its process is gone. (Two processes breaking the same stale lock at the same instant
                # could both succeed; that needs a crash followed by two simultaneous starts.)
                path.unlink(missing_ok=True)
                taken = _create(path)
    except OSError as error:
        raise InputError(out, "", f"cannot write here ({error.strerror or error}); check {option}") from None
    if not taken:
        holder = _holder(path)
        who = f"process {holder[0]}" + (f" on {holder[1]}" if holder[1] else "") if holder else "another process"
        raise InputError(out, "", f"is being written by {who} (lock {path.name}); wait for it to finish, or "
                                  f"delete {path} if no such process runs")
    try:
        yield path
    finally:
        path.unlink(missing_ok=True)
