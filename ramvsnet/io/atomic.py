"""Atomic file and folder writes: readers never see a half-written output.

A writer gets a temporary path next to the target (same folder, so ``os.replace`` is a rename on one file
system; same suffix, so writers that choose a format from the suffix, like ``cv2.imwrite``, still work). On
success the temporary path replaces the target; on an exception (a SIGTERM included: the command line turns it
into an interrupt) it is removed and the target is left as it was. Temporary names carry their writer's pid
(:mod:`ramvsnet.io.temp_names`), and each write first sweeps those of writers that were killed (SIGKILL).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ramvsnet.io.temp_names import is_stale, owned_prefix, sweep_stale

__all__ = ["atomic_directory", "atomic_path", "default_dir_mode", "default_file_mode"]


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
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(target.parent, f".{target.stem}.tmp-", target.suffix)
    fd, tmp_name = tempfile.mkstemp(prefix=owned_prefix(f".{target.stem}.tmp-"), suffix=target.suffix,
                                    dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        # mkstemp makes 0600 files (and some writers recreate the file): outputs get the usual permissions.
        os.chmod(tmp, default_file_mode())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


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
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    _sweep_directory_leftovers(target)
    tmp = Path(tempfile.mkdtemp(prefix=owned_prefix(f"{target.name}.tmp-"), dir=target.parent))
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
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not target.exists() and (old / target.name).exists():
            os.replace(old / target.name, target)  # interrupted between the two renames: the old output stays
        raise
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
