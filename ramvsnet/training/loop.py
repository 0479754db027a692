"""The training loop: data order, schedule, steps, checkpoints, logs and the final export.

A run folder holds::

    RUN/checkpoint.safetensors   the last good checkpoint (atomic; see ramvsnet.training.checkpoint)
    RUN/log.jsonl                one JSON line per optimiser step (step, epoch, lr, loss, per-stage terms, skips)
    RUN/model.safetensors        the final weights (ramvsnet.models.weights format, card in its metadata)
    RUN/card.json                the same card: command, seeds, steps, wall time, machine, metrics
    RUN/config.json              the train and model configs (written with the first checkpoint)

``max_steps`` stops the run after that many optimiser steps in total (a checkpoint is written; the export only
when the schedule is complete or ``export_on_stop``). Resuming continues from the checkpoint's step with the
stored configuration: the loss curve continues exactly as if never stopped (same data order, crops, RNG,
optimiser state, learning rate).
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from ramvsnet import __version__
from ramvsnet.data.dataset import DatasetConfig, MVSDataset, collate_samples
from ramvsnet.errors import InputError
from ramvsnet.inference.planes import training_relative_spacing
from ramvsnet.io.atomic import atomic_path
from ramvsnet.io.output_path import check_output_file, check_output_folder
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import save_weights
from ramvsnet.training.checkpoint import CHECKPOINT_NAME, Checkpoint, load_checkpoint, save_checkpoint
from ramvsnet.training.config import TrainConfig, check_loss_fits_model, config_to_json
from ramvsnet.training.data_order import (
    check_crop_fits,
    epoch_order,
    load_training_scenes,
    rank_micro_batches,
    steps_per_epoch,
)
from ramvsnet.training.distributed import (
    DistributedContext,
    broadcast_module_state,
    init_distributed,
    shutdown_distributed,
)
from ramvsnet.training.precision import resolve_precision
from ramvsnet.training.schedule import distance_enabled, learning_rate, set_learning_rate
from ramvsnet.training.seeding import capture_rng, restore_rng, seed_everything
from ramvsnet.training.step import StepResult, optimisation_step

__all__ = ["StepRecord", "TrainRequest", "TrainResult", "check_train_outputs", "train"]

LOG_NAME = "log.jsonl"
CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"
CARD_NAME = "card.json"


@dataclass
class TrainRequest:
    """One call of :func:`train`.

    Attributes:
        config: the schedule (ignored on resume: the checkpoint's is used, with ``resume_overrides`` applied).
        model_config: the architecture (ignored on resume).
        data: scene folders, DTU roots or folders of scenes.
        out: the run folder.
        resume: continue from ``out/checkpoint.safetensors``.
        max_steps: stop after this many optimiser steps in total (None = the whole schedule).
        rerun: write a Rerun recording to this file.
        device: ``auto``, ``cpu`` or ``cuda``.
        progress: show a tqdm bar (rank 0).
        command: the command line, for the card.
        preset, model_name: for the card.
        export_on_stop: also export weights when ``max_steps`` stops the run early.
        init_weights: start from the tensors of this weights file instead of a random initialisation (a
            curriculum: e.g. the shipped weights, then more steps under a new schedule). Every tensor the model
            shares with the file must match in shape; tensors of modules the file lacks (e.g. a new
            ``distance_network``) keep their random initialisation. Recorded in the card. Ignored on resume.
    """

    config: TrainConfig
    model_config: ModelConfig
    data: list[Path]
    out: Path
    resume: bool = False
    max_steps: int | None = None
    rerun: Path | None = None
    device: str = "auto"
    progress: bool = True
    command: list[str] = field(default_factory=list)
    preset: str = ""
    model_name: str = ""
    export_on_stop: bool = False
    init_weights: Path | None = None


@dataclass
class StepRecord:
    """One line of ``log.jsonl``."""

    step: int
    epoch: int
    lr: float
    loss: float
    depth: list[float]
    distance: list[float] | None
    grad_norm: float
    skipped: bool
    reason: str
    terms: dict[str, float] | None = None


@dataclass
class TrainResult:
    """What :func:`train` did in this call.

    Attributes:
        records: the steps run by this call (rank 0's view of its own micro-batches).
        step: optimiser steps done in total.
        finished: the whole schedule is done.
        weights: the exported weights file, or None.
        checkpoint: the last checkpoint written.
        wall_s: training wall time in total (all calls), seconds.
        skipped: steps skipped by the non-finite guard in this call.
        model: this process's network (unwrapped from DDP) as it ended.
    """

    records: list[StepRecord]
    step: int
    finished: bool
    weights: Path | None
    checkpoint: Path
    wall_s: float
    skipped: int
    model: CascadeMVSNet | None = None


def _machine(ctx: DistributedContext) -> dict[str, Any]:
    info: dict[str, Any] = {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                            "python": platform.python_version(), "torch": torch.__version__,
                            "cpu_threads": torch.get_num_threads(), "device": str(ctx.device),
                            "world_size": ctx.world_size}
    if ctx.device.type == "cuda":
        info["gpu"] = torch.cuda.get_device_name(ctx.device)
    return info


def _build_model(model_config: ModelConfig, config: TrainConfig, ctx: DistributedContext) -> tuple[
        CascadeMVSNet, torch.nn.Module]:
    core = CascadeMVSNet(model_config)
    if ctx.enabled and config.sync_batchnorm:
        core = torch.nn.SyncBatchNorm.convert_sync_batchnorm(core)
    freeze_untrainable(core, config.trainable)
    core = core.to(ctx.device)
    set_training_mode(core)
    if not ctx.enabled:
        return core, core
    ids = [ctx.device.index] if ctx.device.type == "cuda" else None
    return core, torch.nn.parallel.DistributedDataParallel(core, device_ids=ids)


def freeze_untrainable(core: torch.nn.Module, trainable: tuple[str, ...]) -> None:
    """``requires_grad = False`` for every parameter that no prefix of ``trainable`` names (nothing when empty).

    Raises:
        InputError: a prefix that names no parameter (``TrainConfig.trainable``).
    """
    if not trainable:
        return
    prefixes = [p.strip(".") for p in trainable]
    params = dict(core.named_parameters())

    def named(name: str, prefix: str) -> bool:
        return name == prefix or name.startswith(prefix + ".")

    for prefix in prefixes:
        if not any(named(name, prefix) for name in params):
            raise InputError("TrainConfig", "trainable", f"{prefix!r} names no parameter of the model "
                                                         f"(top level: {sorted({n.split('.')[0] for n in params})})")
    for name, param in params.items():
        param.requires_grad_(any(named(name, prefix) for prefix in prefixes))


def set_training_mode(core: torch.nn.Module) -> None:
    """``core.train()``, except that batch norms whose parameters are all frozen run in eval mode, so that their
    running statistics stay as initialised (:func:`freeze_untrainable`)."""
    core.train()
    for module in core.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            params = list(module.parameters())
            if params and not any(p.requires_grad for p in params):
                module.eval()


def _initialise(core: CascadeMVSNet, path: Path) -> dict[str, Any]:
    """Loads the tensors ``core`` shares with the weights file ``path``; returns what the card records."""
    from ramvsnet.io.digest import sha256_of
    from ramvsnet.models.weights import read_card, read_tensors

    tensors = read_tensors(path)
    own = core.state_dict()
    shared = {k: v for k, v in tensors.items() if k in own}
    for name, t in shared.items():
        if t.shape != own[name].shape:
            raise InputError(path, name, f"has shape {tuple(t.shape)}, the model needs {tuple(own[name].shape)}")
    if not shared:
        raise InputError(path, "tensors", "shares no tensor with the model being trained")
    core.load_state_dict(shared, strict=False)
    card = read_card(path)
    return {"path": str(path), "sha256": sha256_of(path),
            "its_steps": card.get("steps"), "its_command": card.get("command"),
            "initialised_tensors": len(shared), "random_tensors": sorted(set(own) - set(shared)),
            "ignored_tensors": sorted(set(tensors) - set(own))}


def _start_run_folder(out: Path, config: TrainConfig, model_config: ModelConfig) -> None:
    """Makes ``out`` the folder of a fresh run, just before its first checkpoint: the files of an earlier run that
    the new one would not replace (log, weights, card) are removed and ``config.json`` is written.

    Done only once the first optimiser steps have succeeded, so a run that fails before (a config or data error,
    out of memory) leaves ``out`` as it was: a rerun of the command is not refused as "already holds a training
    run", and an ``--overwrite`` that fails keeps the earlier run.
    """
    out.mkdir(parents=True, exist_ok=True)
    for name in (LOG_NAME, WEIGHTS_NAME, CARD_NAME):
        (out / name).unlink(missing_ok=True)
    text = json.dumps({"train": json.loads(config_to_json(config)), "model": json.loads(model_config.to_json())},
                      indent=2) + "\n"
    with atomic_path(out / CONFIG_NAME) as tmp:
        tmp.write_text(text)


_WORKER_ERROR_PREFIX = f"{InputError.__module__}.{InputError.__qualname__}: "


def _next_batch(iterator: Any) -> Any:
    """``next(iterator)`` of a DataLoader; an InputError raised in a worker process (which torch re-raises as a
    RuntimeError holding the worker's traceback) is raised again as the InputError's one line."""
    try:
        return next(iterator)
    except RuntimeError as error:
        lines = [line for line in str(error).splitlines() if line.startswith(_WORKER_ERROR_PREFIX)]
        if not lines:
            raise
        source, _, message = lines[-1][len(_WORKER_ERROR_PREFIX):].partition(": ")
        raise InputError(source, "", message) from None


def _append_log(path: Path, records: list[StepRecord]) -> None:
    with path.open("a") as handle:
        for record in records:
            handle.write(json.dumps(asdict(record)) + "\n")


def _truncate_log(path: Path, step: int) -> None:
    """Keeps the log lines of steps before ``step`` (a resume re-runs the later ones)."""
    if not path.is_file():
        return
    kept = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["step"] < step]
    with atomic_path(path) as tmp:
        tmp.write_text("".join(line + "\n" for line in kept))


def _metrics(log_path: Path) -> dict[str, float]:
    records = [json.loads(line) for line in log_path.read_text().splitlines() if line.strip()]
    done = [r for r in records if not r["skipped"]]
    tail = done[-max(1, len(done) // 10):] if done else []
    metrics: dict[str, float] = {"steps_logged": float(len(records)),
                                 "steps_skipped": float(sum(r["skipped"] for r in records))}
    probes = [r["terms"] for r in done if r.get("terms")]
    if probes:
        probe_tail = probes[-max(1, len(probes) // 2):]
        for key in ("distance_share", "trunk_grad_depth", "trunk_grad_distance"):
            metrics[f"{key}_last_half_probes"] = sum(p[key] for p in probe_tail) / len(probe_tail)
    if tail:
        metrics["loss_last10pct"] = sum(r["loss"] for r in tail) / len(tail)
        for s in range(len(tail[0]["depth"])):
            metrics[f"depth_l1_stage{s + 1}_last10pct"] = sum(r["depth"][s] for r in tail) / len(tail)
        with_distance = [r for r in tail if r["distance"]]
        if with_distance:
            metrics["distance_l1_stage3_last10pct"] = (sum(r["distance"][-1] for r in with_distance)
                                                       / len(with_distance))
        metrics["loss_first"] = done[0]["loss"]
    return metrics


def check_train_outputs(out: str | Path, rerun: str | Path | None = None) -> None:
    """InputError naming the path unless the run folder ``out`` (and the recording ``rerun``) can be written.

    Nothing is created; :func:`train` calls it before any work, the command line before it deletes anything.
    ``rerun`` must end in ``.rrd`` (a Rerun recording of the training curves, as ``ramvsnet record`` writes).
    """
    check_output_folder(out, "--out")
    if rerun is not None:
        check_output_file(rerun, "--rerun")
        if Path(rerun).suffix != ".rrd":  # as ``ramvsnet record`` says
            raise InputError(rerun, "", "the recording must end in .rrd")


def train(request: TrainRequest) -> TrainResult:
    """Runs (or resumes) training as ``request`` says; see the module docstring for the run folder.

    Raises:
        InputError: an ``out`` or ``rerun`` that cannot be written, unreadable data or checkpoint, a scene without
            GT depth, too few items for one batch, stage weights that do not fit the model's stages, a crop larger
            than the training images; once training runs, a GT depth map with no valid pixel (at its first use).
            All but the last are raised before anything is written; nothing is written to ``out`` before the first
            checkpoint.
    """
    check_train_outputs(request.out, request.rerun)
    ctx = init_distributed(request.device)
    try:
        return _train(request, ctx)
    finally:
        shutdown_distributed(ctx)


def _train(request: TrainRequest, ctx: DistributedContext) -> TrainResult:
    out = Path(request.out)
    checkpoint_path = out / CHECKPOINT_NAME
    log_path = out / LOG_NAME
    resumed: Checkpoint | None = load_checkpoint(checkpoint_path) if request.resume else None
    config = resumed.train_config if resumed else request.config
    model_config = resumed.model_config if resumed else request.model_config
    precision = resolve_precision(config.amp, ctx.device)

    check_loss_fits_model(config, model_config)
    scenes = load_training_scenes([Path(p) for p in request.data])
    check_crop_fits(scenes, (config.crop_height, config.crop_width))
    dataset = MVSDataset(scenes, DatasetConfig(num_views=config.num_views, height=config.crop_height,
                                               width=config.crop_width, mode="train", max_zoom=config.max_zoom,
                                               seed=config.seed, min_views=config.min_views))
    global_batch = config.batch_size * config.grad_accumulation * ctx.world_size
    per_epoch = steps_per_epoch(len(dataset), global_batch)
    total_steps = per_epoch * config.epochs
    stop_at = total_steps if request.max_steps is None else min(total_steps, request.max_steps)

    seed_everything(config.seed)
    core, model = _build_model(model_config, config, ctx)
    optimizer = torch.optim.Adam([p for p in core.parameters() if p.requires_grad], lr=config.lr,
                                 betas=config.adam_betas,
                                 weight_decay=config.weight_decay)
    scaler = precision.scaler()
    step, wall_before, skipped_before = 0, 0.0, 0
    if resumed is not None:
        try:
            core.load_state_dict(resumed.model, strict=True)
            optimizer.load_state_dict(resumed.optimizer)
        except (RuntimeError, ValueError, KeyError) as exc:
            raise InputError(checkpoint_path, "model", f"does not fit the stored config ({exc})") from None
        if scaler is not None and resumed.scaler:
            scaler.load_state_dict(resumed.scaler)
        restore_rng(resumed.rng)
        step, wall_before = resumed.step, resumed.wall_s
        skipped_before = int(resumed.extra.get("skipped", 0))
    init_info: dict[str, Any] | None = resumed.extra.get("init") if resumed is not None else None
    if resumed is None and request.init_weights is not None:
        init_info = _initialise(core, Path(request.init_weights))
    if ctx.is_main and resumed is not None:
        _truncate_log(log_path, step)
    # A fresh run writes nothing to ``out`` until its first checkpoint (see _start_run_folder).
    folder_started = resumed is not None

    rerun = None
    if request.rerun is not None and ctx.is_main:
        from ramvsnet.training.rerun_log import TrainingRecorder

        rerun = TrainingRecorder(request.rerun, volumes=bool(config.rerun_volume_every))

    records: list[StepRecord] = []
    pending: list[StepRecord] = []
    skipped = 0
    started = time.perf_counter()

    def write_checkpoint() -> None:
        nonlocal folder_started
        broadcast_module_state(core, ctx)
        if not ctx.is_main:
            return
        if not folder_started:
            _start_run_folder(out, config, model_config)
            folder_started = True
        _append_log(log_path, pending)
        pending.clear()
        epoch_now, position = divmod(step, per_epoch)
        save_checkpoint(checkpoint_path, Checkpoint(
            train_config=config, model_config=model_config, step=step, epoch=epoch_now, position=position,
            model=core.state_dict(), optimizer=optimizer.state_dict(),
            scaler=scaler.state_dict() if scaler is not None else None, rng=capture_rng(),
            wall_s=wall_before + time.perf_counter() - started,
            extra={"skipped": skipped_before + skipped, "world_size": ctx.world_size,
                   **({"init": init_info} if init_info else {})}))

    bar = tqdm(total=stop_at, initial=step, disable=not (request.progress and ctx.is_main), unit="step",
               dynamic_ncols=True, desc="train")
    try:
        while step < stop_at:
            epoch, position = divmod(step, per_epoch)
            dataset.set_epoch(epoch)
            order = epoch_order(len(dataset), config.seed, epoch)
            last_in_epoch = min(per_epoch, stop_at - epoch * per_epoch)
            batches = [b for t in range(position, last_in_epoch)
                       for b in rank_micro_batches(order, t, config.batch_size, config.grad_accumulation,
                                                   ctx.rank, ctx.world_size)]
            loader = DataLoader(dataset, batch_sampler=batches, collate_fn=collate_samples,
                                num_workers=config.num_workers, pin_memory=ctx.device.type == "cuda")
            iterator = iter(loader)
            for _ in range(position, last_in_epoch):
                micro = [_next_batch(iterator).to(ctx.device) for _ in range(config.grad_accumulation)]
                lr = learning_rate(config, step, per_epoch)
                set_learning_rate(optimizer, lr)
                result: StepResult = optimisation_step(model, optimizer, micro, config.loss,
                                                       distance_enabled(config, epoch), precision, scaler, ctx,
                                                       config.max_grad_norm,
                                                       probe=bool(config.term_probe_every
                                                                  and step % config.term_probe_every == 0))
                record = StepRecord(step=step, epoch=epoch, lr=lr, loss=result.loss, depth=result.depth,
                                    distance=result.distance, grad_norm=result.grad_norm,
                                    skipped=result.skipped, reason=result.reason,
                                    terms=asdict(result.terms) if result.terms is not None else None)
                records.append(record)
                pending.append(record)
                if result.skipped:
                    skipped += 1
                    bar.write(f"step {step}: skipped ({result.reason})")
                if rerun is not None:
                    rerun.log_step(step, lr, result)
                    if config.rerun_volume_every and step % config.rerun_volume_every == 0:
                        core.eval()
                        with torch.no_grad():
                            rerun.log_volumes(step, core.forward_batch(micro[0]))
                        set_training_mode(core)
                step += 1
                if not result.skipped:
                    bar.set_postfix(loss=f"{result.loss:.4g}", lr=f"{lr:.2e}", refresh=False)
                bar.update(1)
                if step % config.checkpoint_every == 0 or step == stop_at or step % per_epoch == 0:
                    write_checkpoint()
    except BaseException:
        bar.leave = False  # the error's one line is what remains on the terminal, not a half-full bar
        raise
    finally:
        bar.close()
        if rerun is not None:
            rerun.close()

    finished = step >= total_steps
    wall = wall_before + time.perf_counter() - started
    weights = None
    if ctx.is_main and (finished or request.export_on_stop):
        weights = _export(request, core, config, model_config, ctx, step, wall, per_epoch, len(dataset), out,
                          init_info)
    return TrainResult(records=records, step=step, finished=finished, weights=weights, checkpoint=checkpoint_path,
                       wall_s=wall, skipped=skipped, model=core)


def _export(request: TrainRequest, core: CascadeMVSNet, config: TrainConfig, model_config: ModelConfig,
            ctx: DistributedContext, step: int, wall: float, per_epoch: int, num_items: int, out: Path,
            init_info: dict[str, Any] | None = None) -> Path:
    card = {
        "trainer": f"ramvsnet {__version__}",
        "command": request.command,
        "preset": request.preset,
        "model": request.model_name or ("ramvsnet" if model_config.distance_branch else "casmvsnet"),
        "data": [str(p) for p in request.data],
        "training_items": num_items,
        "seed": config.seed,
        "steps": step,
        "epochs": step / per_epoch,
        "steps_per_epoch": per_epoch,
        "global_batch": config.batch_size * config.grad_accumulation * ctx.world_size,
        "wall_s": round(wall, 3),
        "machine": _machine(ctx),
        "precision": resolve_precision(config.amp, ctx.device).name,
        "train_config": json.loads(config_to_json(config)),
        "metrics": _metrics(out / LOG_NAME),
        "initialised_from": init_info,
        "trained_relative_spacing": training_relative_spacing(request.data, model_config.num_hypotheses[0],
                                                              config.max_zoom),
    }
    weights = save_weights(core, out / WEIGHTS_NAME, card=card)
    with atomic_path(out / CARD_NAME) as tmp:
        tmp.write_text(json.dumps(card, indent=2) + "\n")
    return weights
