"""Training checkpoints: one safetensors file, written atomically, read without unpickling anything.

Layout of ``RUN/checkpoint.safetensors``:

* tensors ``model/<name>`` — the network's ``state_dict`` (unwrapped from DDP);
* tensors ``optim/<param index>/<key>`` — Adam's per-parameter tensors (``exp_avg``, ``exp_avg_sq``, ``step``);
* tensors ``rng/torch_cpu``, ``rng/torch_cuda/<i>``, ``rng/numpy_keys``, ``rng/python_state`` — rank 0's
  global generator states;
* header metadata (strings): ``format = "ramvsnet-train-checkpoint"``, ``format_version = "1"``,
  ``train_config`` and ``model_config`` (JSON of the dataclasses) and ``state`` (JSON: step, epoch, position in
  the epoch's data order, Adam's param groups and non-tensor state, GradScaler state, the RNG metadata, wall
  time so far).

The learning-rate schedule is a pure function of the step (:mod:`ramvsnet.training.schedule`), so there is no
scheduler state to store beyond the step. The file is written to a temporary name in the same folder and renamed
over the previous checkpoint (:func:`ramvsnet.io.atomic.atomic_path`): a crash or kill during writing leaves
the last good checkpoint in place.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path
from ramvsnet.models.config import ModelConfig
from ramvsnet.training.config import TrainConfig, config_from_json, config_to_json
from ramvsnet.training.seeding import RNGState

__all__ = ["CHECKPOINT_NAME", "FORMAT", "Checkpoint", "load_checkpoint", "save_checkpoint"]

FORMAT = "ramvsnet-train-checkpoint"
FORMAT_VERSION = "1"
CHECKPOINT_NAME = "checkpoint.safetensors"


@dataclass
class Checkpoint:
    """Everything needed to continue a run exactly.

    Attributes:
        train_config, model_config: the run's configuration.
        step: optimiser steps done (the next step's index).
        epoch: the epoch of the next step (0-based).
        position: optimiser steps of ``epoch`` already done (where the next batch starts in the epoch's order).
        model: the network's state_dict.
        optimizer: ``torch.optim.Optimizer.state_dict()`` form.
        scaler: GradScaler state (fp16 AMP) or None.
        rng: rank 0's generator states.
        wall_s: training wall time so far, seconds.
        extra: JSON-able run facts (world size, skipped steps ...).
    """

    train_config: TrainConfig
    model_config: ModelConfig
    step: int
    epoch: int
    position: int
    model: dict[str, torch.Tensor]
    optimizer: dict[str, Any]
    scaler: dict[str, Any] | None
    rng: RNGState
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


def _split_optimizer(state_dict: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors: dict[str, torch.Tensor] = {}
    plain: dict[str, dict[str, Any]] = {}
    for index, values in state_dict["state"].items():
        for key, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optim/{index}/{key}"] = value.detach().to("cpu").contiguous()
            else:
                plain.setdefault(str(index), {})[key] = value
    return tensors, {"param_groups": state_dict["param_groups"], "plain_state": plain}


def save_checkpoint(path: str | Path, checkpoint: Checkpoint) -> Path:
    """Writes ``checkpoint`` to ``path`` atomically (temp file + rename); returns the path."""
    tensors = {f"model/{k}": v.detach().to("cpu").contiguous() for k, v in checkpoint.model.items()}
    optim_tensors, optim_json = _split_optimizer(checkpoint.optimizer)
    tensors.update(optim_tensors)
    rng = checkpoint.rng
    tensors["rng/torch_cpu"] = rng.torch_cpu.contiguous()
    for i, s in enumerate(rng.torch_cuda):
        tensors[f"rng/torch_cuda/{i}"] = s.to("cpu").contiguous()
    tensors["rng/numpy_keys"] = rng.numpy_keys.contiguous()
    tensors["rng/python_state"] = rng.python_state.contiguous()
    state = {
        "step": checkpoint.step, "epoch": checkpoint.epoch, "position": checkpoint.position,
        "optimizer": optim_json, "scaler": checkpoint.scaler, "wall_s": checkpoint.wall_s,
        "rng": {"numpy_meta": rng.numpy_meta, "python_meta": rng.python_meta, "cuda_count": len(rng.torch_cuda)},
        "extra": checkpoint.extra,
    }
    metadata = {"format": FORMAT, "format_version": FORMAT_VERSION,
                "train_config": config_to_json(checkpoint.train_config),
                "model_config": checkpoint.model_config.to_json(), "state": json.dumps(state)}
    path = Path(path)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=metadata)
    return path


def _int_keys(state: dict[str, Any]) -> dict[int, Any]:
    return {int(k): v for k, v in state.items()}


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Reads a checkpoint written by :func:`save_checkpoint`.

    Raises:
        InputError: the file is missing, not a safetensors file, not a training checkpoint, or inconsistent.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "checkpoint does not exist (nothing to resume)")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            metadata = dict(f.metadata() or {})
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # safetensors raises its own error type on corrupt files
        raise InputError(path, "", f"is not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if metadata.get("format") != FORMAT:
        raise InputError(path, "format", f"is not a ramvsnet training checkpoint ({metadata.get('format')!r})")
    if metadata.get("format_version") != FORMAT_VERSION:
        raise InputError(path, "format_version", f"unsupported version {metadata.get('format_version')!r}")
    try:
        state = json.loads(metadata["state"])
        train_config = config_from_json(metadata["train_config"], source=str(path))
        model_config = ModelConfig.from_json(metadata["model_config"], source=str(path))
        optim_state: dict[int, dict[str, Any]] = {}
        for index, plain in _int_keys(state["optimizer"]["plain_state"]).items():
            optim_state.setdefault(index, {}).update(plain)
        for key, value in tensors.items():
            if key.startswith("optim/"):
                _, index, name = key.split("/", 2)
                optim_state.setdefault(int(index), {})[name] = value
        rng_meta = state["rng"]
        rng = RNGState(
            torch_cpu=tensors["rng/torch_cpu"],
            torch_cuda=[tensors[f"rng/torch_cuda/{i}"] for i in range(int(rng_meta["cuda_count"]))],
            numpy_keys=tensors["rng/numpy_keys"], numpy_meta=list(rng_meta["numpy_meta"]),
            python_state=tensors["rng/python_state"], python_meta=list(rng_meta["python_meta"]),
        )
        return Checkpoint(
            train_config=train_config, model_config=model_config, step=int(state["step"]),
            epoch=int(state["epoch"]), position=int(state["position"]),
            model={k[len("model/"):]: v for k, v in tensors.items() if k.startswith("model/")},
            optimizer={"state": optim_state, "param_groups": state["optimizer"]["param_groups"]},
            scaler=state.get("scaler"), rng=rng, wall_s=float(state.get("wall_s", 0.0)),
            extra=dict(state.get("extra", {})),
        )
    except InputError:
        raise
    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as exc:
        raise InputError(path, "state", f"is incomplete or malformed ({type(exc).__name__}: {exc})") from None
