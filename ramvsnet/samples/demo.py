"""The demo scene: one small synthetic scene that renders in seconds on a laptop CPU.

9 views of 256×320 (a DTU-like rig, one lighting), seed 2023; see :mod:`ramvsnet.synth`. ``ramvsnet demo``
writes it and runs inference, fusion, meshing and the workbench on it.

The folder holds ``manifest.sha256`` (the SHA-256 of every file, in ``sha256sum`` format, so ``sha256sum -c
manifest.sha256`` checks it too). A copy is reused only when every file it lists is there with its digest: a
damaged copy (a file truncated, edited or deleted) is reported, and rewritten with ``overwrite`` (``sample demo
--overwrite``; ``ramvsnet demo`` repairs its own copy).
"""

from __future__ import annotations

import json
from pathlib import Path

from ramvsnet import __version__
from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path
from ramvsnet.io.digest import sha256_of
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.destination import build_scene_folder, is_scene_folder
from ramvsnet.synth.scene_writer import FORMAT_VERSION, render_scene

__all__ = ["DEMO_CONFIG", "MANIFEST_NAME", "damaged_file", "write_demo_scene"]

#: The demo scene's settings.
DEMO_CONFIG = SynthConfig(views=9, height=256, width=320, lightings=1, seed=2023)
#: The digest list written into the demo folder.
MANIFEST_NAME = "manifest.sha256"


def _is_current_demo(out: Path) -> bool:
    try:
        info = json.loads((out / "scene.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    settings = DEMO_CONFIG
    if not isinstance(info, dict) or not isinstance(info.get("settings"), dict):
        return False
    return (info.get("generator") == "ramvsnet.synth"
            and info.get("version") == __version__ and info.get("format") == FORMAT_VERSION
            and info.get("seed") == settings.seed and info.get("scene_index") == 0
            and info["settings"].get("views") == settings.views
            and info["settings"].get("height") == settings.height
            and info["settings"].get("width") == settings.width
            and info["settings"].get("lightings") == settings.lightings)


def _write_manifest(folder: Path) -> None:
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST_NAME)
    lines = [f"{sha256_of(p)}  {p.relative_to(folder).as_posix()}\n" for p in files]
    with atomic_path(folder / MANIFEST_NAME) as tmp:
        tmp.write_text("".join(lines), encoding="utf-8")


def damaged_file(out: str | Path) -> str | None:
    """None when the demo folder ``out`` holds every file of its manifest with its digest, else what is wrong.

    Returns:
        A short description of the first problem (``"images/00000003.png: differs from the manifest"``,
        ``"manifest.sha256: missing"``), or None for an intact copy.
    """
    out = Path(out)
    try:
        text = (out / MANIFEST_NAME).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return f"{MANIFEST_NAME}: missing or unreadable"
    entries = [line.split("  ", 1) for line in text.splitlines() if line.strip()]
    if not entries or any(len(e) != 2 or len(e[0]) != 64 for e in entries):
        return f"{MANIFEST_NAME}: not a list of SHA-256 digests"
    root = out.resolve()
    for digest, name in entries:
        path = out / name
        if not path.resolve().is_relative_to(root):
            return f"{MANIFEST_NAME}: names a file outside the folder ({name})"
        if not path.is_file():
            return f"{name}: missing"
        try:
            if sha256_of(path) != digest:
                return f"{name}: differs from the manifest (damaged or edited)"
        except OSError as error:
            return f"{name}: unreadable ({error.strerror or error})"
    return None


def write_demo_scene(out: str | Path, *, overwrite: bool = False, repair: bool = False) -> Path:
    """Write the demo scene folder at ``out`` (a few seconds), or reuse an intact copy.

    The scene is deterministic, so a folder that already holds it (same generator version and settings, per its
    scene.json, and every file matching ``manifest.sha256``) is returned as it is.

    Args:
        out: the scene folder.
        overwrite: replace a different scene, or a damaged copy of the demo scene, already at ``out``.
        repair: replace a damaged copy of the demo scene (but no other scene): what ``ramvsnet demo`` does with
            the copy in its own folder.

    Returns:
        ``out`` as a Path.

    Raises:
        InputError: ``out`` unwritable, holding another scene without ``overwrite``, holding a damaged copy of the
            demo scene without ``overwrite`` or ``repair`` (naming the damaged file), or holding other files.
    """
    out = Path(out)
    if is_scene_folder(out) and _is_current_demo(out):
        problem = damaged_file(out)
        if problem is None:
            return out
        if not (overwrite or repair):
            name, _, what = problem.partition(": ")
            raise InputError(out / name, "", f"{what}: this copy of the demo scene is damaged; use --overwrite "
                                             "to rewrite it")
        overwrite = True
    DEMO_CONFIG.validate()

    def fill(folder: Path) -> None:
        render_scene(folder, DEMO_CONFIG, 0)
        _write_manifest(folder)

    return build_scene_folder(out, fill, overwrite=overwrite)
