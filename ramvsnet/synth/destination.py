"""Creating one scene folder atomically: checks on the destination, a staging folder, a rename at the end."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from ramvsnet.errors import InputError
from ramvsnet.io.temp_names import owned_prefix, sweep_stale

__all__ = ["STAGING_PREFIX", "build_scene_folder", "check_scene_destination", "is_scene_folder"]

#: Staging folders are ``<STAGING_PREFIX><pid>-<host>-<random>`` (see :mod:`ramvsnet.io.temp_names`): an interrupted
#: writer removes its own, the next writer sweeps those of killed ones.
STAGING_PREFIX = ".ramvsnet-staging-"


def is_scene_folder(path: Path) -> bool:
    """True when ``path`` looks like a scene folder: it has ``pair.txt`` or ``cams/`` (a damaged scene that lost
    one of them still counts, so ``--overwrite`` can restore it). ``images/`` alone does not: a COLMAP project or a
    photo folder has one too, and ``--overwrite`` would delete it."""
    return path.is_dir() and any((path / name).exists() for name in ("pair.txt", "cams"))


def check_scene_destination(out: Path, overwrite: bool) -> None:
    """Refuse an ``out`` that is a file, a non-empty non-scene folder, or a scene folder without ``overwrite``.

    Raises:
        InputError: naming ``out``.
    """
    if not out.exists():
        return
    if not out.is_dir():
        raise InputError(out, "", "exists and is not a folder")
    if is_scene_folder(out):
        if not overwrite:
            raise InputError(out, "", "already holds a scene (use --overwrite to replace it)")
    elif any(out.iterdir()):
        raise InputError(out, "", "is not empty and is not a scene folder; choose a new or empty folder")


def build_scene_folder(out: str | Path, fill: Callable[[Path], None], *, overwrite: bool = False) -> Path:
    """Create the scene folder ``out`` by calling ``fill(folder)`` on a staging folder, then renaming it.

    The staging folder lives in ``out``'s parent (same file system); an existing ``out`` is replaced only once
    the new one is complete. On any error the staging folder is removed and ``out`` is left as it was.

    Raises:
        InputError: from :func:`check_scene_destination`; an unwritable parent; an OSError while writing.
    """
    out = Path(out)
    check_scene_destination(out, overwrite)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        sweep_stale(out.parent, STAGING_PREFIX)
        staging = Path(tempfile.mkdtemp(prefix=owned_prefix(STAGING_PREFIX), dir=out.parent))
    except OSError as error:
        raise InputError(out, "", f"cannot write there ({error.strerror or error})") from None
    try:
        built = staging / "scene"
        built.mkdir()
        fill(built)
        if out.exists():
            os.replace(out, staging / "old")
        os.replace(built, out)
    except BaseException as error:
        if not out.exists() and (staging / "old").is_dir():
            os.replace(staging / "old", out)  # interrupted between the two renames: the old scene stays
        if not isinstance(error, OSError):
            raise
        raise InputError(out, "", f"cannot write the scene ({error.strerror or error})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out
