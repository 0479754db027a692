"""Where the weights that ship inside the package live.

``RAMVSNET_WEIGHTS_DIR`` points the lookup at another folder holding ``ramvsnet.safetensors`` and
``casmvsnet.safetensors`` (e.g. weights trained on DTU), for every command that uses the bundled weights.
"""

from __future__ import annotations

import os
from pathlib import Path

from ramvsnet.errors import InputError

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
MODEL_NAMES = ("ramvsnet", "casmvsnet")


def bundled_weights(model: str) -> Path:
    """The bundled ``.safetensors`` file of ``model`` ("ramvsnet" or "casmvsnet").

    Raises:
        InputError: unknown model name, or this installation ships no weights for it.
    """
    if model not in MODEL_NAMES:
        raise InputError("--model", "", f"must be one of {', '.join(MODEL_NAMES)}, got {model!r}")
    folder = Path(os.environ.get("RAMVSNET_WEIGHTS_DIR") or WEIGHTS_DIR)
    path = folder / f"{model}.safetensors"
    if not path.is_file():
        raise InputError(path, "", f"no bundled weights for {model}; pass --weights PATH "
                         "(train some with `ramvsnet train`)")
    return path
