"""CasMVSNet checkpoints of alibaba/cascade-stereo as this project's casmvsnet weights.

A cascade-stereo checkpoint is a ``torch.save`` pickle of ``{"model": state_dict, ...}`` (``train.py`` adds
``epoch`` and ``optimizer``; keys carry a ``module.`` prefix when saved from a ``DataParallel`` model). It is read
with ``torch.load(weights_only=True)``: only tensors and plain containers are rebuilt, so a file that needs a full
unpickle (any other Python object) is refused rather than run.

The reference's tensors map one to one onto :class:`~ramvsnet.models.cascade.CascadeMVSNet` with
``ModelConfig.casmvsnet()``'s layers (:func:`reference_key`; the card records the whole mapping). What the two
compute differently is covered by ModelConfig's reference-compatibility fields, all set by
:func:`cascade_stereo_config`: images fed in [0, 1] without the ImageNet normalisation, the reference's warp
(``align_corners=False``, no validity mask), its half-pixel depth upsampling, its unclamped refinement window and
its base interval ``(depth_max − depth_min) / 192``. docs/ARCHITECTURE.md ("Importing cascade-stereo checkpoints")
lists them with their measured effect and the agreement reached (tests/importers/test_cascade_stereo.py, against
the reference's own outputs in tests/fixtures/cascade_stereo/).

Outside the model (the caller's part): cascade-stereo's DTU loader scales the cam files' depth interval by
``interval_scale`` (1.06 in its scripts) before building its 192 depth values, so the range it sweeps is
``[DEPTH_MIN, DEPTH_MIN + 191 · 1.06 · DEPTH_INTERVAL]``; this project's cam reader ends at ``DEPTH_MIN +
(DEPTH_NUM − 1) · DEPTH_INTERVAL`` or DEPTH_MAX. Write DEPTH_MAX into the cam files to sweep the reference's range.
Run with ``inference_precision = "fp32"`` (``infer --precision fp32``) to reproduce it; bf16 convolutions move the
depth by a few percent of the range.
"""

from __future__ import annotations

import json
import pickle
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from ramvsnet import __version__
from ramvsnet.errors import InputError
from ramvsnet.io.digest import sha256_of
from ramvsnet.io.output_path import check_output_file
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import save_weights_and_card

__all__ = ["REFERENCE_COMMIT", "cascade_stereo_config", "check_outputs", "import_cascade_stereo", "key_mapping",
           "read_cascade_stereo_state_dict", "reference_key"]

#: The alibaba/cascade-stereo commit whose CasMVSNet this importer was checked against (the fixture's).
REFERENCE_COMMIT = "2ae7da65515c82025383a0fbee8d6fe063dc7101"
#: The reference's DTU settings (``train.py``/``test.py`` defaults): planes and interval ratios per stage, and the
#: number of depth values its loader makes (``--numdepth``), which fixes its base interval.
REFERENCE_NDEPTHS = (48, 32, 8)
REFERENCE_INTERVAL_RATIOS = (4.0, 2.0, 1.0)
REFERENCE_NUMDEPTH = 192
#: At most this many key names per list in an error message.
_LISTED_KEYS = 6

# Our module path → the reference's, per layer group (see reference_key).
_CONV_BN = {"0": "conv", "1": "bn"}  # our conv-BN(-ReLU) Sequentials → the reference's Conv2d/Conv3d wrappers
_FPN_LAYERS = {"out_quarter": "out1", "lateral_half": "inner1", "lateral_full": "inner2", "out_half": "out2",
               "out_full": "out3"}
_UNET_BLOCKS = {"conv0": "conv0", "down1.0": "conv1", "down1.1": "conv2", "down2.0": "conv3", "down2.1": "conv4",
                "down3.0": "conv5", "down3.1": "conv6", "up2": "conv7", "up1": "conv9", "up0": "conv11"}


def cascade_stereo_config(unet_base_channels: int = 8) -> ModelConfig:
    """The casmvsnet config that computes what cascade-stereo's CasMVSNet (DTU settings) computes.

    Args:
        unet_base_channels: the reference's ``cr_base_chs`` (the same for the three stages).
    """
    return ModelConfig.casmvsnet(num_hypotheses=REFERENCE_NDEPTHS, interval_ratios=REFERENCE_INTERVAL_RATIOS,
                                 unet_base_channels=unet_base_channels, image_normalization="none",
                                 warp_convention="cascade-stereo", depth_upsampling="half-pixel",
                                 hypothesis_window="cascade-stereo", base_interval_divisor=REFERENCE_NUMDEPTH)


def reference_key(key: str) -> str:
    """The cascade-stereo state-dict key of one of our casmvsnet state-dict keys.

    Raises:
        ValueError: ``key`` is not a casmvsnet key (a programming error: the model gained a layer).
    """
    match = re.fullmatch(r"features\.encoder\.level(\d)\.(\d)\.([01])\.(\w+)", key)
    if match:
        level, block, layer, name = match.groups()
        return f"feature.conv{level}.{block}.{_CONV_BN[layer]}.{name}"
    match = re.fullmatch(r"features\.top_down\.(\w+)\.(weight|bias)", key)
    if match and match.group(1) in _FPN_LAYERS:
        return f"feature.{_FPN_LAYERS[match.group(1)]}.{match.group(2)}"
    match = re.fullmatch(r"regularizations\.(\d+)\.(.+)\.([01])\.(\w+)", key)
    if match and match.group(2) in _UNET_BLOCKS:
        stage, block, layer, name = match.groups()
        return f"cost_regularization.{stage}.{_UNET_BLOCKS[block]}.{_CONV_BN[layer]}.{name}"
    match = re.fullmatch(r"prob_heads\.(\d+)\.conv\.weight", key)
    if match:
        return f"cost_regularization.{match.group(1)}.prob.weight"
    raise ValueError(f"no cascade-stereo counterpart for casmvsnet key {key!r}")


def key_mapping(config: ModelConfig | None = None) -> dict[str, str]:
    """Reference key → our key for every tensor of the casmvsnet model of ``config`` (default: the import's)."""
    model = CascadeMVSNet(config if config is not None else cascade_stereo_config())
    return {reference_key(key): key for key in model.state_dict()}


def _listed(keys: list[str]) -> str:
    shown = ", ".join(keys[:_LISTED_KEYS])
    more = f", ... ({len(keys) - _LISTED_KEYS} more)" if len(keys) > _LISTED_KEYS else ""
    return f"{len(keys)} [{shown}{more}]"


def read_cascade_stereo_state_dict(path: str | Path) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """The CasMVSNet state dict of a cascade-stereo checkpoint, ``module.`` prefixes removed, nothing unpickled.

    Args:
        path: a ``torch.save`` file of ``{"model": state_dict, ...}`` (a bare state dict is taken too).

    Returns:
        (state dict with the reference's key names, facts for the card: top-level keys, epoch).

    Raises:
        InputError: missing or unreadable file, a file that needs a full unpickle, or no tensor state dict in it.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "checkpoint does not exist")
    try:
        loaded = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(exc))
        if found:
            raise InputError(path, "", f"needs a full unpickle (it refers to the Python global {found.group(1)}, "
                             "not only to tensors and plain containers), which could run code from the file; "
                             "refused. Re-save the checkpoint as {'model': state_dict}") from None
        raise InputError(path, "", "is not a readable PyTorch checkpoint (torch.load with weights_only=True "
                         "failed)") from None
    except Exception as exc:  # zip, EOF and runtime errors of torch.load on files that are no checkpoint
        raise InputError(path, "", f"is not a readable PyTorch checkpoint ({type(exc).__name__})") from None
    if isinstance(loaded, Mapping) and isinstance(loaded.get("model"), Mapping):
        state = loaded["model"]
        facts: dict[str, Any] = {"top_level_keys": sorted(str(k) for k in loaded)}
        if isinstance(loaded.get("epoch"), int):
            facts["epoch"] = loaded["epoch"]
    elif isinstance(loaded, Mapping) and loaded and all(isinstance(v, Tensor) for v in loaded.values()):
        state, facts = loaded, {"top_level_keys": []}
    else:
        kind = f"keys {sorted(str(k) for k in loaded)[:_LISTED_KEYS]}" if isinstance(loaded, Mapping) else \
            type(loaded).__name__
        raise InputError(path, "model", f"expected a cascade-stereo checkpoint {{'model': state_dict}}, got {kind}")
    tensors: dict[str, Tensor] = {}
    for key, value in state.items():
        if not isinstance(key, str) or not isinstance(value, Tensor):
            raise InputError(path, f"model.{key}", f"is a {type(value).__name__}, not a tensor")
        name = key.removeprefix("module.")
        if name in tensors:
            raise InputError(path, f"model.{key}", "appears twice (with and without the 'module.' prefix)")
        tensors[name] = value
    return tensors, facts


def _check_finite(checkpoint: Path, key: str, tensor: Tensor) -> None:
    """Refuse a floating-point tensor holding NaN or infinite values (``infer`` would refuse the converted file).

    Raises:
        InputError: naming the checkpoint and the reference's tensor ``model.<key>``.
    """
    if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
        bad = int((~torch.isfinite(tensor)).sum())
        raise InputError(checkpoint, f"model.{key}", f"holds {bad} NaN or infinite values of {tensor.numel()} "
                         "(a damaged checkpoint, or a training run that diverged); refused")


def _existing_output_problem(path: Path, is_ours: Callable[[Path], bool], overwrite: bool) -> str | None:
    """Why the existing output ``path`` may not be replaced (None: it is absent, or ours and ``overwrite``)."""
    if not (path.exists() or path.is_symlink()):
        return None
    if not overwrite:
        return "already exists; pass --overwrite to replace it"
    if not path.is_file() or not is_ours(path):
        return "exists and is not a ramvsnet weights file or card; refusing to replace it: choose another --out"
    return None


def _is_weights_file(path: Path) -> bool:
    """True when ``path`` is a readable ramvsnet weights file (its header says so)."""
    from ramvsnet.models.weights import read_card

    try:
        read_card(path)
    except InputError:
        return False
    return True


def _is_card(path: Path) -> bool:
    """True when ``path`` is a JSON object naming a model: a weights card."""
    try:
        card = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(card, dict) and "model" in card


def check_outputs(out: Path, overwrite: bool) -> None:
    """Refuse an ``out`` (or its card ``out.json``) that exists, unless ``overwrite`` and it is a ramvsnet weights
    file (card); refuse an ``out`` that cannot be written.

    Raises:
        InputError: naming the file.
    """
    if out.suffix != ".safetensors":
        raise InputError(out, "", "the weights file must end in .safetensors (its card is written beside it as "
                         ".json)")
    for path, is_ours in ((out, _is_weights_file), (out.with_suffix(".json"), _is_card)):
        problem = _existing_output_problem(path, is_ours, overwrite)
        if problem is not None:
            raise InputError(path, "", problem)
    check_output_file(out)


def import_cascade_stereo(checkpoint: Path, out: Path, *, overwrite: bool = False) -> Path:
    """Converts a cascade-stereo CasMVSNet checkpoint into casmvsnet weights with a JSON card beside them.

    Writes ``out`` (safetensors: tensors, config and card in the header, see :mod:`ramvsnet.models.weights`) and
    ``out`` with the suffix ``.json`` (the card: the checkpoint's sha256, the key mapping reference → ours, the
    config, the reference settings), each atomically. The weights load with
    :func:`ramvsnet.models.weights.load_model` and ``ramvsnet infer --model casmvsnet --weights OUT``.

    Args:
        checkpoint: the cascade-stereo checkpoint (``.ckpt``).
        out: the ``.safetensors`` file to write.
        overwrite: replace an existing ``out`` and card (only a ramvsnet weights file and card are replaced).

    Returns:
        ``out``.

    Raises:
        InputError: the checkpoint is unreadable, needs a full unpickle, or is not a cascade-stereo CasMVSNet
            (one line listing the missing and unexpected keys, or the first tensor of the wrong shape or with NaN or
            infinite values); ``out`` or its card exists (without ``overwrite``; with it, unless they are a
            ramvsnet weights file and card) or cannot be written.
    """
    checkpoint, out = Path(checkpoint), Path(out)
    check_outputs(out, overwrite)
    tensors, facts = read_cascade_stereo_state_dict(checkpoint)
    # cr_base_chs: the output channels of each stage's first 3D conv (8 in the reference's scripts).
    first_convs = [tensors.get(f"cost_regularization.{s}.conv0.conv.weight") for s in range(3)]
    bases = sorted({int(t.shape[0]) for t in first_convs if t is not None and t.dim() == 5})
    if len(bases) > 1:
        raise InputError(checkpoint, "cost_regularization", f"stages have different cr_base_chs {bases}; only one "
                         "base for all stages is supported")
    config = cascade_stereo_config(bases[0] if bases else 8)
    model = CascadeMVSNet(config)
    expected = model.state_dict()
    mapping = {reference_key(key): key for key in expected}

    missing = sorted(set(mapping) - set(tensors))
    unexpected = sorted(set(tensors) - set(mapping))
    if not unexpected and all(key.endswith(".num_batches_tracked") for key in missing):
        # It only counts training steps (unused in eval); checkpoints of older PyTorch versions lack it.
        for key in missing:
            tensors[key] = torch.zeros_like(expected[mapping[key]])
        missing = []
    if missing or unexpected:
        parts = ([f"missing {_listed(missing)}"] if missing else []) + \
            ([f"unexpected {_listed(unexpected)}"] if unexpected else [])
        raise InputError(checkpoint, "model", "is not a cascade-stereo CasMVSNet state dict (fpn, 3 stages, "
                         f"refine off): {'; '.join(parts)}")
    converted: dict[str, Tensor] = {}
    for ref_key, our_key in mapping.items():
        source, target = tensors[ref_key], expected[our_key]
        if tuple(source.shape) != tuple(target.shape):
            raise InputError(checkpoint, f"model.{ref_key}", f"has shape {tuple(source.shape)}, a cascade-stereo "
                             f"CasMVSNet has {tuple(target.shape)}")
        if source.is_floating_point() != target.is_floating_point():
            raise InputError(checkpoint, f"model.{ref_key}", f"has dtype {source.dtype}, expected {target.dtype}")
        converted[our_key] = source.to(target.dtype).contiguous()
        _check_finite(checkpoint, ref_key, converted[our_key])  # after the cast: a float64 beyond float32 is inf
    model.load_state_dict(converted, strict=True)

    card = {
        "model": "casmvsnet",
        "source": {"repository": "alibaba/cascade-stereo", "network": "CasMVSNet", "file": checkpoint.name,
                   "sha256": sha256_of(checkpoint), "bytes": checkpoint.stat().st_size, **facts},
        "importer": {"command": "ramvsnet import cascade-stereo", "ramvsnet": __version__, "torch": torch.__version__,
                     "checked_against_commit": REFERENCE_COMMIT},
        "reference_settings": {"ndepths": list(REFERENCE_NDEPTHS), "depth_interals_ratio":
                               list(REFERENCE_INTERVAL_RATIOS), "numdepth": REFERENCE_NUMDEPTH, "arch_mode": "fpn",
                               "cr_base_chs": [config.unet_base_channels] * 3, "share_cr": False, "refine": False},
        "config": json.loads(config.to_json()),
        "key_mapping": mapping,
        "notes": ("Matches the reference in fp32 (infer --precision fp32). Inputs as cascade-stereo's loaders give "
                  "them, except the depth range: its DTU loader sweeps DEPTH_MIN + 191 x interval_scale x "
                  "DEPTH_INTERVAL (interval_scale 1.06 in its scripts), this project DEPTH_MIN + (DEPTH_NUM - 1) x "
                  "DEPTH_INTERVAL or DEPTH_MAX; see docs/ARCHITECTURE.md, 'Importing cascade-stereo checkpoints'."),
    }
    return save_weights_and_card(model, out, card)
