"""The ``--device`` option: turn what a user typed into a torch device that exists on this machine.

``auto`` means CUDA when available, else the CPU. Anything else must name a device this machine has (``cpu``,
``cuda``, ``cuda:N`` with N below the number of GPUs, ``mps`` on Apple silicon); the check happens before any work,
so a typo costs one line, not a traceback after the scene is loaded.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ramvsnet.errors import InputError

if TYPE_CHECKING:  # torch is imported when a device is resolved, so the command-line parser stays light
    import torch

__all__ = ["DEVICE_KINDS", "TRAIN_DEVICE_KINDS", "device_help", "resolve_device"]

#: Device types the commands run on.
DEVICE_KINDS = ("cpu", "cuda", "mps")
#: Device types training runs on.
TRAIN_DEVICE_KINDS = ("cpu", "cuda")


def device_help(kinds: tuple[str, ...] = DEVICE_KINDS, note: str = "") -> str:
    """The ``--device`` help text, the same in every command: the names ``kinds`` allow, ``note``, the default."""
    names = ", ".join(["auto (CUDA when available, else cpu)", *(f"{k}, {k}:N" if k == "cuda" else k for k in kinds)])
    return f"{names}{'; ' + note if note else ''}; checked before any work (default: auto)"


def resolve_device(text: str, option: str = "--device", *, kinds: tuple[str, ...] = DEVICE_KINDS) -> torch.device:
    """The torch device ``text`` names, checked against this machine.

    Args:
        text: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` or ``mps`` (case and surrounding blanks ignored).
        option: the option name to blame in the error.
        kinds: the device types the caller supports (``train`` takes ``cpu`` and ``cuda`` only).

    Returns:
        ``cuda`` (no index: the current GPU) or ``cpu`` for ``auto``; else the device named, with its index.

    Raises:
        InputError: ``<option>: ...`` for an unknown name, a type outside ``kinds``, CUDA (or MPS) on a machine
            without it, or a GPU index this machine does not have.
    """
    import torch

    name = str(text).strip().lower()
    expected = ", ".join(["auto", *(f"{k}, {k}:N" if k == "cuda" else k for k in kinds)])
    if name == "auto":
        return torch.device("cuda" if "cuda" in kinds and torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError, TypeError):
        raise InputError(option, "", f"unknown device {text!r} (expected {expected})") from None
    if device.type not in kinds:
        raise InputError(option, "", f"device {text!r} is not supported here (expected {expected})")
    if device.type == "cpu":
        if device.index not in (None, 0):
            raise InputError(option, "", f"unknown device {text!r} (expected {expected})")
        return torch.device("cpu")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise InputError(option, "", f"{text!r} asks for CUDA but this machine has no usable CUDA device "
                                         "(use --device cpu or auto)")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise InputError(option, "", f"{text!r}: no such GPU, this machine has {count} (cuda:0 to "
                                         f"cuda:{count - 1})")
        return device
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise InputError(option, "", f"{text!r} asks for Apple MPS but it is not available here (use --device cpu)")
    return device
