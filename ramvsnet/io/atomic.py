"""Atomic file and folder writes: readers never see a half-written output.

A writer gets a temporary path next to the target (same folder, so ``os.replace`` is a rename on one file
system; same suffix, so writers that choose a format from the suffix, like ``cv2.imwrite``, still work). On
success the temporary path replaces the target; on an exception (a SIGTERM included: the command line turns it
into an interrupt) it is removed and the target is left as it was. Temporary names carry their writer's pid
(:mod:`ramvsnet.io.temp_names`), and each write first sweeps those of writers that were killed (SIGKILL).

A destination that cannot take the output (a read-only or full file system, a folder of another user) is a user
problem, not a bug: the OS error raised while creating, writing or renaming the temporary becomes an
:class:`~ramvsnet.errors.InputError` naming the final path and the OS reason (the temporary is still removed).
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ramvsnet.errors import InputError
from ramvsnet.io.temp_names import is_stale, owned_prefix, sweep_stale

__all__ = ["WRITE_ERRNOS", "atomic_directory", "atomic_path", "default_dir_mode", "default_file_mode",
           "destination_error"]

#: OS errors that say the destination cannot take an output: a read-only file system, no permission, no space left.
WRITE_ERRNOS = frozenset({errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EDQUOT})
#: Errors that are the destination's whatever file they name (reading never runs out of space).
_SPACE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})
#: How writers built on Rust (safetensors) report an OS error: only in their message, ``... (os error 28)``.
_FOREIGN_OS_ERROR = re.compile(r"\(os error (\d+)\)")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def default_file_mode() -> int:
    """The mode a plain ``open(path, "w")`` would give a new file (0o666 minus the umask)."""
    return 0o666 & ~_umask()


def default_dir_mode() -> int:
    """The mode a plain ``mkdir`` would give a new folder (0o777 minus the umask)."""
    return 0o777 & ~_umask()


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary file path in ``path``'s folder; rename it onto ``path`` when the block succeeds.

    The parent folder is created if needed. The temporary file exists (empty) when yielded; writers may
    overwrite or replace it.

    Args:
        path: the final file path.

    Yields:
        The temporary path, with the same suffix as ``path``.

    Raises:
        InputError: naming ``path``: it is a folder, its folder cannot be created, or the temporary cannot be
            created, written or renamed for a reason in :data:`WRITE_ERRNOS` (read-only, no permission, no space
            left).
    """
    target = Path(path)
    if target.is_dir():
        raise InputError(target, "", "is a folder, not a file; remove or rename it")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        sweep_stale(target.parent, f".{target.stem}.tmp-", target.suffix)
        fd, tmp_name = tempfile.mkstemp(prefix=owned_prefix(f".{target.stem}.tmp-"), suffix=target.suffix,
                                        dir=target.parent)
        os.close(fd)
    except OSError as error:
        raise _cannot_write(target, error) from None
    tmp = Path(tmp_name)
    try:
        yield tmp
        # mkstemp makes 0600 files (and some writers recreate the file): outputs get the usual permissions.
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, target)
    except BaseException as error:
        tmp.unlink(missing_ok=True)
        reason = destination_error(error, target.parent)
        if reason is None:
            raise
        raise _cannot_write(target, reason) from None


@contextmanager
def atomic_directory(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder ``<path>.tmp-XXXX`` next to ``path``; move it onto ``path`` on success.

    An existing ``path`` is replaced only once the new folder is complete (it is renamed aside, the new folder
    renamed in, then the old one deleted). On an exception the temporary folder is deleted. The leftovers of a
    killed earlier writer of ``path`` are swept first: its temporary folder is deleted, and a previous ``path`` it
    had renamed aside is put back when nothing took its place.

    Args:
        path: the final folder path.

    Yields:
        The temporary folder (created, empty).

    Raises:
        InputError: naming ``path`` (or the file under it that failed): the folder cannot be created, or writing
            into it fails for a reason in :data:`WRITE_ERRNOS`.
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _sweep_directory_leftovers(target)
        tmp = Path(tempfile.mkdtemp(prefix=owned_prefix(f"{target.name}.tmp-"), dir=target.parent))
    except OSError as error:
        raise _cannot_write(target, error) from None
    old: Path | None = None
    try:
        yield tmp
        # mkdtemp makes 0700 folders: the finished output gets what mkdir would have given it.
        os.chmod(tmp, default_dir_mode())
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=owned_prefix(f"{target.name}.old-"), dir=target.parent))
            os.replace(target, old / target.name)
            os.replace(tmp, target)
        else:
            os.replace(tmp, target)
    except BaseException as error:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not target.exists() and (old / target.name).exists():
            os.replace(old / target.name, target)  # interrupted between the two renames: the old output stays
        renamed = _moved_to_target(error, tmp, target) if isinstance(error, InputError) else None
        if renamed is not None:
            raise renamed from None
        reason = destination_error(error, tmp)
        if reason is None:
            raise
        failed = _final_path(reason.filename, tmp, target) if reason.filename is not None else None
        raise _cannot_write(failed or target, reason) from None
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _sweep_directory_leftovers(target: Path) -> None:
    """Delete the ``<target>.tmp-*`` folders of killed writers; put back a ``target`` one of them left aside."""
    sweep_stale(target.parent, f"{target.name}.tmp-")
    old_prefix = f"{target.name}.old-"
    try:
        candidates = [p for p in target.parent.iterdir() if p.name.startswith(old_prefix)]
    except OSError:
        return
    for old in candidates:
        kept = old / target.name
        if not target.exists() and kept.is_dir() and is_stale(old.name, old_prefix):
            os.replace(kept, target)  # killed between its two renames: the previous output comes back
    sweep_stale(target.parent, old_prefix)


def destination_error(error: BaseException, folder: Path) -> OSError | None:
    """The OS error in ``error`` that says an output in ``folder`` cannot be written, or None when it is another error.

    An ``OSError`` counts when its errno is in :data:`WRITE_ERRNOS` and it names no file, a file in ``folder`` or
    ``folder`` itself (a permission error on an input read meanwhile is the input's); a full disk counts whatever it
    names. A writer that reports the OS error only in its message (safetensors: ``... (os error 28)``) counts for
    the same errnos.
    """
    if isinstance(error, OSError):
        if error.errno not in WRITE_ERRNOS:
            return None
        if error.errno in _SPACE_ERRNOS or error.filename is None or _inside(error.filename, folder):
            return error
        return None
    if isinstance(error, InputError) or not isinstance(error, Exception):  # already reported, or an interrupt
        return None
    match = _FOREIGN_OS_ERROR.search(str(error))
    if match is None or int(match.group(1)) not in WRITE_ERRNOS:
        return None
    code = int(match.group(1))
    return OSError(code, os.strerror(code))


def _inside(name: object, folder: Path) -> bool:
    """True when the path ``name`` is ``folder`` or lies under it."""
    try:
        path = Path(os.path.abspath(os.fsdecode(name)))  # type: ignore[arg-type]
    except TypeError:
        return False
    folder = Path(os.path.abspath(folder))
    return path == folder or folder in path.parents


def _cannot_write(target: Path, error: OSError) -> InputError:
    """The InputError for an output ``target`` the file system refused: the path and the OS reason."""
    return InputError(target, "", f"cannot be written ({error.strerror or error})")


def _moved_to_target(error: InputError, tmp: Path, target: Path) -> InputError | None:
    """``error`` naming the final path of the file it names inside the temporary folder ``tmp`` (which is gone);
    None when it names something else."""
    final = _final_path(error.source, tmp, target)
    return None if final is None else InputError(final, error.field, error.message)


def _final_path(name: object, tmp: Path, target: Path) -> Path | None:
    """Where the path ``name`` inside the temporary folder ``tmp`` would have been once renamed onto ``target``;
    None when ``name`` is not inside ``tmp``."""
    if not _inside(name, tmp):
        return None
    inner = os.path.relpath(os.path.abspath(os.fsdecode(name)), os.path.abspath(tmp))  # type: ignore[arg-type]
    return target / inner
