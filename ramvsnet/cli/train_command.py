"""``ramvsnet train``: train RA-MVSNet or CasMVSNet from a preset, with ``--set`` overrides, resumable."""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

from ramvsnet.cli.options import add_quiet_flag
from ramvsnet.devices import TRAIN_DEVICE_KINDS, device_help
from ramvsnet.models.config import ModelConfig
from ramvsnet.supervision.losses import LossConfig
from ramvsnet.training.config import TrainConfig, apply_overrides
from ramvsnet.training.presets import MODEL_NAMES, PRESETS, build_model_config, get_preset

_EPILOG_HEAD = """\
--set keys (the dataclass fields; values as JSON, e.g. --set lr=5e-4 --set lr_milestones=[4,6]
--set loss.distance_weight=0.2 --set model.num_hypotheses=[48,32,8]):
"""


def _epilog() -> str:
    lines = [_EPILOG_HEAD]
    lines.append("  schedule: " + ", ".join(f.name for f in fields(TrainConfig) if f.name != "loss"))
    lines.append("  loss.*:   " + ", ".join(f.name for f in fields(LossConfig)))
    lines.append("  model.*:  " + ", ".join(f.name for f in fields(ModelConfig)))
    lines.append("")
    lines.append("presets:")
    lines.extend(f"  {name}: {preset.description}" for name, preset in PRESETS.items())
    lines.append("")
    lines.append("Writes RUN/checkpoint.safetensors (atomic, resumable), RUN/log.jsonl, and at the end "
                 "RUN/model.safetensors + RUN/card.json. Distributed: torchrun --nproc_per_node N -m ramvsnet "
                 "train ... (DDP; gloo on CPU, nccl on CUDA; --set batch_size is per process).")
    return "\n".join(lines)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train", help="train a model from a preset schedule",
        description="Train RA-MVSNet (or the CasMVSNet baseline) on scene folders with GT depth.",
        epilog=_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="synthetic-cpu", choices=list(PRESETS),
                        help="training schedule (default: synthetic-cpu)")
    parser.add_argument("--data", nargs="+", type=Path, required=True, metavar="DIR",
                        help="scene folders with depths/, folders of scene folders, or DTU training roots")
    parser.add_argument("--out", type=Path, required=True, metavar="RUN_DIR",
                        help="run folder for checkpoints, log, weights and card")
    parser.add_argument("--model", default=None, choices=MODEL_NAMES,
                        help="architecture (default: ramvsnet); ignored with --resume (the checkpoint's is used)")
    parser.add_argument("--resume", action="store_true",
                        help="continue RUN_DIR/checkpoint.safetensors exactly (its stored config is used)")
    parser.add_argument("--overwrite", action="store_true",
                        help="start afresh in a RUN_DIR that already holds a run (its checkpoint, weights, card and "
                             "log are replaced when the new run writes its first checkpoint); without it, or "
                             "--resume, such a RUN_DIR is refused")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config field (repeatable; see the keys below); not with --resume")
    parser.add_argument("--max-steps", type=int, default=None, metavar="N",
                        help="stop after N optimiser steps in total (checkpoint written; resume later)")
    parser.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                        help="also record losses (and volumes every rerun_volume_every steps) to a Rerun file")
    parser.add_argument("--device", default="auto",
                        help=device_help(TRAIN_DEVICE_KINDS, "one process; under torchrun each rank takes "
                                                             "cuda:LOCAL_RANK"))
    parser.add_argument("--export-on-stop", action="store_true",
                        help="also export model.safetensors and card.json when --max-steps stops the run early")
    parser.add_argument("--init", type=Path, default=None, metavar="WEIGHTS",
                        help="start from these weights (.safetensors) instead of a random initialisation; tensors "
                             "of modules they lack stay random; recorded in the card (ignored with --resume)")
    add_quiet_flag(parser)
    parser.set_defaults(func=run)


def previous_run_files(out: Path) -> list[Path]:
    """The files of an earlier training run in ``out`` (checkpoint first), which a fresh run would replace."""
    from ramvsnet.training.checkpoint import CHECKPOINT_NAME
    from ramvsnet.training.loop import CARD_NAME, CONFIG_NAME, LOG_NAME, WEIGHTS_NAME

    names = (CHECKPOINT_NAME, WEIGHTS_NAME, CARD_NAME, LOG_NAME, CONFIG_NAME)
    return [out / name for name in names if (out / name).is_file()]


def run(args: argparse.Namespace) -> int:
    from ramvsnet.devices import resolve_device
    from ramvsnet.errors import InputError
    from ramvsnet.training.loop import TrainRequest, check_train_outputs, train

    resolve_device(args.device, kinds=TRAIN_DEVICE_KINDS)  # fail on a bad --device before any work
    check_train_outputs(args.out, args.rerun)  # and on an --out or --rerun that cannot be written
    previous = previous_run_files(args.out)
    if args.resume and args.overwrite:
        raise InputError("--overwrite", "", "cannot be combined with --resume (continue the run, or start afresh)")
    if previous and not (args.resume or args.overwrite):
        raise InputError(args.out, previous[0].name, "already holds a training run; pass --resume to continue it "
                                                     "or --overwrite to replace it")

    preset = get_preset(args.preset)
    model_config = build_model_config(args.model or "ramvsnet", preset)
    config, model_config = apply_overrides(preset.train, model_config, args.overrides)
    if args.resume and args.overrides:
        raise InputError("--set", "", "cannot change the config of a resumed run (its checkpoint's is used)")
    if args.max_steps is not None and args.max_steps < 1:
        raise InputError("--max-steps", "", f"must be a positive integer, got {args.max_steps}")
    # --overwrite: the earlier run's files are replaced when the new run writes its first checkpoint (train removes
    # the log, weights and card then), so a run that fails before that leaves the earlier one as it was.
    result = train(TrainRequest(
        config=config, model_config=model_config, data=list(args.data), out=args.out, resume=args.resume,
        max_steps=args.max_steps, rerun=args.rerun, device=args.device, progress=not args.quiet,
        command=["ramvsnet", *sys.argv[1:]] if sys.argv and "ramvsnet" in sys.argv[0] else list(sys.argv),
        # A resumed run takes its architecture from the checkpoint; its card names the model from that config.
        preset=args.preset, model_name="" if args.resume else (args.model or "ramvsnet"),
        export_on_stop=args.export_on_stop, init_weights=args.init))
    state = "finished" if result.finished else "stopped"
    where = f", weights {result.weights}" if result.weights else f", checkpoint {result.checkpoint}"
    print(f"train: {state} at step {result.step} ({result.skipped} skipped) in {result.wall_s:.1f} s{where}")
    return 0
