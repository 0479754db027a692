"""Model weights as safetensors files: tensors plus the config and a model card in the header metadata.

Layout: the ``state_dict`` tensors of :class:`CascadeMVSNet` under their usual names; header metadata (strings)
``format = "ramvsnet-weights"``, ``format_version = "1"``, ``config`` (:meth:`ModelConfig.to_json`) and ``card``
(a JSON object: whatever the trainer records, e.g. data set, epochs, metrics). Loading never unpickles: safetensors
reads raw tensors and a JSON header only. Any unreadable, foreign or mismatching file raises
:class:`~ramvsnet.errors.InputError` naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path
from ramvsnet.io.json_object import parse_json_object
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig

FORMAT = "ramvsnet-weights"
FORMAT_VERSION = "1"


def save_weights(model: CascadeMVSNet, path: str | Path, card: dict[str, Any] | None = None) -> Path:
    """Writes ``model``'s weights, config and ``card`` to ``path`` (atomically).

    Args:
        model: the network.
        path: destination ``.safetensors`` file; its folder is created.
        card: JSON-serialisable model card (provenance, training schedule, metrics).

    Returns:
        The path written.
    """
    try:
        card_json = json.dumps(card or {}, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise InputError(str(path), "card", f"is not JSON-serialisable ({exc})") from None
    tensors = {name: t.detach().to("cpu").contiguous() for name, t in model.state_dict().items()}
    metadata = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": model.config.to_json(),
                "card": card_json}
    path = Path(path)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=metadata)
    return path


def save_weights_and_card(model: CascadeMVSNet, path: str | Path, card: dict[str, Any]) -> Path:
    """:func:`save_weights`, plus the card as readable JSON beside the file (``path`` with suffix ``.json``, indented,
    also atomic): the shipped weights' cards are read there."""
    path = save_weights(model, path, card=card)
    with atomic_path(path.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(card, indent=2) + "\n", encoding="utf-8")
    return path


def _read(path: Path, with_tensors: bool) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    if path.is_dir():
        raise InputError(str(path), "", "is a folder, not a weights file (a training run's weights are "
                                        "RUN/model.safetensors)")
    if not path.is_file():
        raise InputError(str(path), "", "weights file does not exist")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            metadata = dict(f.metadata() or {})
            tensors = {k: f.get_tensor(k) for k in f.keys()} if with_tensors else {}
    except InputError:
        raise
    except Exception as exc:  # safetensors raises its own error type, OSError or ValueError on corrupt files
        raise InputError(str(path), "", f"is not a readable safetensors weights file ({exc})") from None
    if metadata.get("format") != FORMAT:
        raise InputError(str(path), "format", f"is not a ramvsnet weights file (format {metadata.get('format')!r})")
    if metadata.get("format_version") != FORMAT_VERSION:
        raise InputError(str(path), "format_version",
                         f"unsupported version {metadata.get('format_version')!r} (expected {FORMAT_VERSION})")
    return metadata, tensors


def read_config(path: str | Path) -> ModelConfig:
    """The :class:`ModelConfig` stored in a weights file (tensors are not read)."""
    metadata, _ = _read(Path(path), with_tensors=False)
    if "config" not in metadata:
        raise InputError(str(path), "config", "missing from the file's metadata")
    return ModelConfig.from_json(metadata["config"], source=str(path))


def read_card(path: str | Path) -> dict[str, Any]:
    """The model card stored in a weights file (tensors are not read)."""
    metadata, _ = _read(Path(path), with_tensors=False)
    return parse_json_object(metadata.get("card", "{}"), str(path), "card")


def load_model(path: str | Path, device: torch.device | str = "cpu") -> CascadeMVSNet:
    """Rebuilds the network from a weights file: config from the metadata, then the tensors (strict).

    Args:
        path: a file written by :func:`save_weights`.
        device: where to put the model.

    Returns:
        The model in eval mode.

    Raises:
        InputError: naming the file (and the tensor): unreadable or foreign file, tensors that do not match the
            stored config, or a floating-point tensor holding NaN or infinite values.
    """
    path = Path(path)
    metadata, tensors = _read(path, with_tensors=True)
    if "config" not in metadata:
        raise InputError(str(path), "config", "missing from the file's metadata")
    config = ModelConfig.from_json(metadata["config"], source=str(path))
    model = CascadeMVSNet(config)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise InputError(str(path), "tensors", f"do not match the stored config: missing {missing[:3]}"
                         f"{'...' if len(missing) > 3 else ''}, unexpected {unexpected[:3]}"
                         f"{'...' if len(unexpected) > 3 else ''}")
    for name, t in tensors.items():
        if t.shape != expected[name].shape or t.dtype != expected[name].dtype:
            raise InputError(str(path), name, f"has shape {tuple(t.shape)} {t.dtype}, the config needs "
                             f"{tuple(expected[name].shape)} {expected[name].dtype}")
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            bad = int((~torch.isfinite(t)).sum())
            raise InputError(str(path), name, f"holds {bad} NaN or infinite values of {t.numel()} (damaged or "
                                              "diverged weights); refusing to load them")
    model.load_state_dict(tensors, strict=True)
    return model.to(device).eval()


def read_tensors(path: str | Path) -> dict[str, torch.Tensor]:
    """The tensors of a weights file written by :func:`save_weights` (format checked, nothing unpickled)."""
    _, tensors = _read(Path(path), with_tensors=True)
    return tensors
