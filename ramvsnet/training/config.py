"""Training configuration: one dataclass whose fields are the source of truth for ``ramvsnet train --set``.

Keys of ``--set key=value``:

* a field of :class:`TrainConfig` (``epochs``, ``lr``, ``crop_height`` ...);
* ``loss.<field>`` for :class:`ramvsnet.supervision.losses.LossConfig` (``loss.distance_weight`` ...);
* ``model.<field>`` for :class:`ramvsnet.models.config.ModelConfig` (``model.num_hypotheses`` ...).

Values are parsed as JSON when they parse (``3``, ``1e-3``, ``true``, ``[32, 16, 8]``) and as plain strings
otherwise, then checked against the field's type. Epochs are counted from 0: ``lr_milestones = (10, 12, 14)``
halves the rate at the start of the 11th, 13th and 15th epoch, and ``distance_start_epoch = 10`` switches the
distance term on for epochs 10, 11, ... (the paper's "from epoch 10" of 16).
"""

from __future__ import annotations

import json
import types
import typing
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal

from ramvsnet.errors import InputError
from ramvsnet.io.json_object import parse_json_object
from ramvsnet.models.config import ModelConfig
from ramvsnet.supervision.losses import LossConfig

__all__ = ["AmpMode", "TrainConfig", "apply_overrides", "check_loss_fits_model", "config_to_json", "config_from_json",
           "parse_override"]

AmpMode = Literal["auto", "bf16", "fp16", "off"]
_AMP_MODES = ("auto", "bf16", "fp16", "off")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on besides the data folders and the model architecture.

    Attributes:
        epochs: passes over the training samples.
        lr: Adam learning rate after warm-up.
        lr_milestones: epochs (0-based) at whose start the rate is multiplied by ``lr_gamma``.
        lr_gamma: the factor at each milestone (the paper: 0.5).
        warmup_steps: optimiser steps of linear warm-up from ``warmup_start_factor × lr`` to ``lr``.
        warmup_start_factor: the first step's fraction of ``lr``.
        adam_betas: Adam's (β1, β2).
        weight_decay: Adam's L2 weight decay.
        distance_start_epoch: first epoch (0-based) with the distance term in the loss.
        num_views: N, views per sample (reference + N−1 sources).
        min_views: when set, each sample's N is drawn uniformly from [min_views, num_views] (a batch takes its
            smallest), so one run learns from two-view pairs and wider sets alike; None = always ``num_views``
            (the paper's N = 5).
        crop_height, crop_width: training crop, pixels (multiples of 32).
        max_zoom: scale augmentation: each item's views are enlarged by a random zoom in [1, max_zoom]
            (log-uniform, never past the native size) before the random crop (1 = off; see
            :class:`ramvsnet.data.dataset.DatasetConfig`).
        batch_size: samples per process per micro-batch.
        grad_accumulation: micro-batches per optimiser step (the global batch is
            ``batch_size × grad_accumulation × world size``).
        max_grad_norm: gradient-norm clip, or 0 for none.
        sync_batchnorm: under DDP, convert BatchNorm to SyncBatchNorm (batch statistics over all ranks).
        amp: ``auto`` (CUDA: bf16 where supported, else fp16 with GradScaler; CPU: off), ``bf16``, ``fp16``
            (CUDA only) or ``off``. CPU training is always float32 (bf16 Conv3d backward is unreliable there).
        seed: seeds python, numpy, torch, the data order and the crops.
        num_workers: DataLoader worker processes (0 = load in the main process).
        checkpoint_every: optimiser steps between checkpoints (one is also written at each epoch end and at exit).
        rerun_volume_every: optimiser steps between volume snapshots in the Rerun recording (0 = none).
        term_probe_every: optimiser steps between measurements of each loss term's share and of its gradient
            norm on the 3D U-Net trunks (two extra backward passes on those steps; 0 = never).
        trainable: names of the parameters to train, as prefixes of ``CascadeMVSNet.named_parameters()`` at a
            dot (``"distance_heads"``, ``"regularizations.2"``); every other parameter stays as initialised, and
            batch norms whose parameters are all frozen keep their running statistics (they run in eval mode).
            Empty (default): every parameter. E.g. re-fitting the distance heads to a weight soup's trunk.
    """

    epochs: int = 16
    lr: float = 1e-3
    lr_milestones: tuple[int, ...] = (10, 12, 14)
    lr_gamma: float = 0.5
    warmup_steps: int = 500
    warmup_start_factor: float = 1.0 / 3.0
    adam_betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.0
    distance_start_epoch: int = 10
    num_views: int = 5
    min_views: int | None = None
    crop_height: int = 512
    crop_width: int = 640
    max_zoom: float = 1.0
    batch_size: int = 2
    grad_accumulation: int = 1
    max_grad_norm: float = 0.0
    sync_batchnorm: bool = False
    amp: AmpMode = "auto"
    seed: int = 0
    num_workers: int = 0
    checkpoint_every: int = 500
    rerun_volume_every: int = 0
    term_probe_every: int = 0
    trainable: tuple[str, ...] = ()
    loss: LossConfig = field(default_factory=LossConfig)

    def __post_init__(self) -> None:
        src = "TrainConfig"
        for name in ("lr_milestones", "adam_betas", "trainable"):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)):
                raise InputError(src, name, f"must be a list, got {value!r}")
            object.__setattr__(self, name, tuple(value))
        if any(not isinstance(p, str) or not p.strip(".") for p in self.trainable):
            raise InputError(src, "trainable", f"must be parameter-name prefixes, got {list(self.trainable)!r}")
        positive_ints = ("epochs", "num_views", "crop_height", "crop_width", "batch_size", "grad_accumulation",
                         "checkpoint_every")
        for name in positive_ints:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise InputError(src, name, f"must be a positive integer, got {value!r}")
        for name in ("warmup_steps", "distance_start_epoch", "seed", "num_workers", "rerun_volume_every",
                     "term_probe_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise InputError(src, name, f"must be a non-negative integer, got {value!r}")
        if self.num_views < 2:
            raise InputError(src, "num_views", f"needs a reference and at least one source (≥ 2), got {self.num_views}")
        if self.min_views is not None and (not isinstance(self.min_views, int) or isinstance(self.min_views, bool)
                                           or not 2 <= self.min_views <= self.num_views):
            raise InputError(src, "min_views", f"must be an integer in [2, num_views = {self.num_views}] or null, "
                                               f"got {self.min_views!r}")
        for name in ("crop_height", "crop_width"):
            if getattr(self, name) % 32:
                raise InputError(src, name, f"must be a multiple of 32, got {getattr(self, name)}")
        if not float(self.lr) > 0:
            raise InputError(src, "lr", f"must be positive, got {self.lr}")
        if not 0 < float(self.lr_gamma) <= 1:
            raise InputError(src, "lr_gamma", f"must lie in (0, 1], got {self.lr_gamma}")
        if not 0 < float(self.warmup_start_factor) <= 1:
            raise InputError(src, "warmup_start_factor", f"must lie in (0, 1], got {self.warmup_start_factor}")
        if any(not isinstance(m, int) or isinstance(m, bool) or m < 0 for m in self.lr_milestones):
            raise InputError(src, "lr_milestones", f"must be non-negative epoch numbers, got {self.lr_milestones}")
        object.__setattr__(self, "lr_milestones", tuple(sorted(self.lr_milestones)))
        if len(self.adam_betas) != 2 or any(not 0 <= float(b) < 1 for b in self.adam_betas):
            raise InputError(src, "adam_betas", f"needs two numbers in [0, 1), got {self.adam_betas}")
        object.__setattr__(self, "adam_betas", tuple(float(b) for b in self.adam_betas))
        for name in ("lr", "lr_gamma", "warmup_start_factor", "weight_decay", "max_grad_norm", "max_zoom"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(src, name, f"must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.max_zoom < 1:
            raise InputError(src, "max_zoom", f"must be at least 1 (1 = no zoom), got {self.max_zoom}")
        if self.weight_decay < 0 or self.max_grad_norm < 0:
            raise InputError(src, "weight_decay" if self.weight_decay < 0 else "max_grad_norm", "must be ≥ 0")
        if self.amp not in _AMP_MODES:
            raise InputError(src, "amp", f"must be one of {_AMP_MODES}, got {self.amp!r}")
        if not isinstance(self.sync_batchnorm, bool):
            raise InputError(src, "sync_batchnorm", f"must be true or false, got {self.sync_batchnorm!r}")
        if isinstance(self.loss, dict):
            loss = dict(self.loss)
            if "sdf_scale_planes" in loss:  # written before τ moved to ModelConfig: the loss was in tanh units
                tau = loss.pop("sdf_scale_planes")
                if tau != 10.0:
                    raise InputError("TrainConfig.loss", "sdf_scale_planes",
                                     f"moved to the model config (model.sdf_scale_planes); got {tau!r}")
                loss.setdefault("distance_units", "tanh")
            object.__setattr__(self, "loss", _build(LossConfig, loss, "TrainConfig.loss"))
        reference_depth = self.loss.reference_depth
        if isinstance(reference_depth, bool) or not isinstance(reference_depth, (int, float)) \
                or not reference_depth > 0:
            raise InputError(src, "loss.reference_depth", f"must be a number > 0, got {reference_depth!r}")


def _build(cls: type, data: dict[str, Any], source: str) -> Any:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(source, "config", f"unknown fields {unknown}")
    values = {k: _coerce(cls, k, v, source) for k, v in data.items()}
    return cls(**values)


def _field_type(cls: type, name: str) -> Any:
    return typing.get_type_hints(cls)[name]


def _coerce(cls: type, name: str, value: Any, source: str) -> Any:
    """``value`` (from JSON) converted to the annotated type of ``cls.name``; InputError when it does not fit."""
    hint = _field_type(cls, name)
    try:
        return _convert(hint, value)
    except (TypeError, ValueError):
        raise InputError(source, name, f"expects {_type_name(hint)}, got {value!r}") from None


def _type_name(hint: Any) -> str:
    """What a field expects, for an error line: ``one of 'views', 'weights'`` for a Literal, ``A or B`` for a
    union, the type's name otherwise."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        return "one of " + ", ".join(repr(arg) for arg in typing.get_args(hint))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(arg) for arg in typing.get_args(hint))
    if origin is tuple:
        return "a list"
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def _convert(hint: Any, value: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is Literal:
        if value not in args:
            raise ValueError(value)
        return value
    if origin in (typing.Union, types.UnionType):
        for arg in args:
            try:
                return _convert(arg, value)
            except (TypeError, ValueError):
                continue
        raise ValueError(value)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise TypeError(value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v) for v in value)
        if len(args) != len(value):
            raise ValueError(value)
        return tuple(_convert(a, v) for a, v in zip(args, value))
    if hint is bool:
        if not isinstance(value, bool):
            raise TypeError(value)
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(value)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(value)
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise TypeError(value)
        return value
    if isinstance(hint, type) and hasattr(hint, "__dataclass_fields__"):
        if isinstance(value, hint):
            return value
        if not isinstance(value, dict):
            raise TypeError(value)
        return _build(hint, value, hint.__name__)
    return value


def parse_override(text: str) -> tuple[str, Any]:
    """``"key=value"`` → (key, value parsed as JSON, or the raw string when it is not JSON)."""
    if "=" not in text:
        raise InputError("--set", text, "expects key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key, value


def _settable_keys() -> list[str]:
    train = [f.name for f in fields(TrainConfig) if f.name != "loss"]
    return (train + [f"loss.{f.name}" for f in fields(LossConfig)]
            + [f"model.{f.name}" for f in fields(ModelConfig)])


def apply_overrides(train: TrainConfig, model: ModelConfig, overrides: list[str]) -> tuple[TrainConfig, ModelConfig]:
    """Applies ``--set key=value`` overrides, validating every key against the dataclasses.

    Raises:
        InputError: an unknown key (the message lists the valid ones) or a value of the wrong type.
    """
    for text in overrides:
        key, value = parse_override(text)
        section, _, name = key.rpartition(".")
        try:
            if section == "" and name in {f.name for f in fields(TrainConfig)} and name != "loss":
                train = replace(train, **{name: _coerce(TrainConfig, name, value, "--set")})
            elif section == "loss" and name in {f.name for f in fields(LossConfig)}:
                loss = replace(train.loss, **{name: _coerce(LossConfig, name, value, "--set")})
                train = replace(train, loss=loss)
            elif section == "model" and name in {f.name for f in fields(ModelConfig)}:
                model = replace(model, **{name: _coerce(ModelConfig, name, value, "--set")})
            else:
                raise InputError("--set", key, f"unknown key; valid keys: {', '.join(_settable_keys())}")
        except InputError as exc:
            if exc.source == "--set" and exc.field != name:
                raise
            raise InputError("--set", key, exc.message) from None  # the key as typed, e.g. model.theta
    check_loss_fits_model(train, model, "--set")
    return train, model


def check_loss_fits_model(train: TrainConfig, model: ModelConfig, source: str = "TrainConfig") -> None:
    """InputError(``source``, ``loss.stage_weights``) unless the loss has one stage weight per stage of the model.

    The two configs are valid on their own; this is the check across them, made before a run writes anything
    (the loss would otherwise fail at the first step).
    """
    stages = len(model.num_hypotheses)
    weights = train.loss.stage_weights
    if len(weights) != stages:
        raise InputError(source, "loss.stage_weights", f"has {len(weights)} weights {list(weights)} but the model "
                                                       f"has {stages} stages (one weight per stage, coarse to fine)")


def config_to_json(config: TrainConfig) -> str:
    """The config as a JSON object string (tuples become lists)."""
    return json.dumps(asdict(config), sort_keys=True)


def config_from_json(text: str, source: str = "TrainConfig") -> TrainConfig:
    """Rebuilds a config from :func:`config_to_json` output; unknown or malformed fields raise InputError."""
    return _build(TrainConfig, parse_json_object(text, source), source)
