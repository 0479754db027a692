"""Checks that an output path can be written, made before any work so that a bad ``--out`` fails in one line.

An output under a regular file (``--out notes.txt/run``), in a folder that refuses new entries (``/proc``, ``/sys``,
a read-only mount, a folder of another user) or an existing path of the wrong kind would otherwise fail only when
the first file is written, after minutes of work and with a traceback. The check finds the nearest existing
ancestor of the path and creates (and at once removes) a probe folder in it: the same operation the command will
do, so whatever the file system refuses is found, whoever runs it (root included). Nothing is left behind.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ramvsnet.errors import InputError

__all__ = ["check_output_file", "check_output_folder"]


def _nearest_existing(path: Path) -> Path:
    """``path`` itself or its nearest ancestor that exists (``.`` for a relative path whose parents are all new)."""
    current = path
    while not (current.exists() or current.is_symlink()):
        parent = current.parent
        if parent == current:
            break
        current = parent
    return current


def _probe(folder: Path, target: Path, option: str) -> None:
    """InputError naming ``target`` unless a new entry can be created in ``folder``."""
    try:
        probe = tempfile.mkdtemp(prefix=".ramvsnet-probe-", dir=folder)
    except OSError as error:
        raise InputError(target, "", f"cannot be written ({error.strerror or error} in {folder}); "
                                     f"check {option}") from None
    os.rmdir(probe)


def _check_creatable(path: Path, option: str) -> None:
    """The parents of the new path ``path`` exist as folders or can be created, and the nearest accepts entries."""
    ancestor = _nearest_existing(path.parent)
    if ancestor.exists() and not ancestor.is_dir():
        raise InputError(path, "", f"cannot be created: {ancestor} is a file, not a folder; check {option}")
    if not ancestor.exists():  # a dangling link on the way
        raise InputError(path, "", f"cannot be created: {ancestor} is a broken link; check {option}")
    _probe(ancestor, path, option)


def check_output_folder(path: str | Path, option: str = "--out") -> None:
    """Raise InputError unless ``path`` is a folder that accepts new files, or a new folder that can be created.

    Args:
        path: the output folder (it may exist; it is not created).
        option: the option that named it, for the message.

    Raises:
        InputError: naming ``path``: it is a file, lies under a file, or its folder refuses new entries.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError(path, "", f"exists and is not a folder; check {option}")
        _probe(path, path, option)
        return
    _check_creatable(path, option)


def check_output_file(path: str | Path, option: str = "--out") -> None:
    """Raise InputError unless the file ``path`` can be written (created, or replaced by a rename next to it).

    Args:
        path: the output file (it may exist; it is not created or changed).
        option: the option that named it, for the message.

    Raises:
        InputError: naming ``path``: it is a folder, lies under a file, or its folder refuses new entries.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "", f"is a folder, not a file; check {option}")
    if path.exists():
        _probe(path.parent, path, option)
        return
    _check_creatable(path, option)
