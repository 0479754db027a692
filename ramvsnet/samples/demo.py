"""The demo scene: one small synthetic scene that renders in seconds on a laptop CPU.

9 views of 256×320 (a DTU-like rig, one lighting), seed 2023; see :mod:`ramvsnet.synth`. ``ramvsnet demo``
writes it and runs inference, fusion, meshing and the workbench on it.
"""

from __future__ import annotations

import json
from pathlib import Path

from ramvsnet import __version__
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.destination import is_scene_folder
from ramvsnet.synth.scene_writer import FORMAT_VERSION, write_scene

__all__ = ["DEMO_CONFIG", "write_demo_scene"]

#: The demo scene's settings.
DEMO_CONFIG = SynthConfig(views=9, height=256, width=320, lightings=1, seed=2023)


def _is_current_demo(out: Path) -> bool:
    try:
        info = json.loads((out / "scene.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    settings = DEMO_CONFIG
    return (isinstance(info, dict) and info.get("generator") == "ramvsnet.synth"
            and info.get("version") == __version__ and info.get("format") == FORMAT_VERSION
            and info.get("seed") == settings.seed and info.get("scene_index") == 0
            and info.get("settings", {}).get("views") == settings.views
            and info.get("settings", {}).get("height") == settings.height
            and info.get("settings", {}).get("width") == settings.width
            and info.get("settings", {}).get("lightings") == settings.lightings)


def write_demo_scene(out: str | Path, *, overwrite: bool = False) -> Path:
    """Write the demo scene folder at ``out`` (a few seconds), or reuse it.

    The scene is deterministic, so a folder that already holds it (same generator version and settings, per its
    scene.json) is returned as it is.

    Args:
        out: the scene folder.
        overwrite: replace a different scene already at ``out``.

    Returns:
        ``out`` as a Path.

    Raises:
        InputError: ``out`` unwritable, holding another scene without ``overwrite``, or holding other files.
    """
    out = Path(out)
    if is_scene_folder(out) and _is_current_demo(out) and (out / "pair.txt").is_file():
        return out
    return write_scene(out, DEMO_CONFIG, overwrite=overwrite)
