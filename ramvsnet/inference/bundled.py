"""Where the weights that ship inside the package live."""

from __future__ import annotations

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
    path = WEIGHTS_DIR / f"{model}.safetensors"
    if not path.is_file():
        raise InputError(path, "", f"no bundled weights for {model}; pass --weights PATH "
                         "(train some with `ramvsnet train`)")
    return path
