"""Training scenes from ``--data`` folders, and the data order of each epoch.

Each epoch visits the items in a permutation seeded by (seed, epoch). Optimiser step ``t`` of the epoch takes the
``G = batch_size × grad_accumulation × world_size`` items ``order[t·G:(t+1)·G]`` (the last incomplete group is
dropped), cut into ``grad_accumulation × world_size`` micro-batches of ``batch_size``; process ``rank`` takes
micro-batches ``rank·A .. rank·A + A − 1``. So one process with ``grad_accumulation = A·N`` sees exactly the
micro-batches that N DDP processes with ``A`` see together — the basis of the DDP equivalence test — and
resuming at step ``t`` only needs ``t``. (This plays the role of ``DistributedSampler``, with the order a pure
function of the seed and epoch.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ramvsnet.data.dtu_training import load_dtu_training
from ramvsnet.data.scene_folder import SceneFolder, load_scene_folder
from ramvsnet.errors import InputError

__all__ = ["epoch_order", "load_training_scenes", "rank_micro_batches", "steps_per_epoch"]


def load_training_scenes(paths: list[Path]) -> list[SceneFolder]:
    """Scenes from each path: a scene folder (has ``pair.txt``), a DTU training root (has ``Rectified/``), or a
    folder of scene folders (as ``ramvsnet synth`` writes). InputError when a path gives no scene."""
    scenes: list[SceneFolder] = []
    for path in paths:
        path = Path(path)
        if not path.is_dir():
            raise InputError(path, "", "training data folder does not exist")
        if (path / "pair.txt").is_file():
            scenes.append(load_scene_folder(path))
        elif (path / "Rectified").is_dir():
            scenes.extend(load_dtu_training(path))
        else:
            children = sorted(p for p in path.iterdir() if p.is_dir() and (p / "pair.txt").is_file())
            if not children:
                raise InputError(path, "", "is neither a scene folder (pair.txt), a DTU training root "
                                           "(Rectified/) nor a folder of scene folders")
            scenes.extend(load_scene_folder(p) for p in children)
    return scenes


def steps_per_epoch(num_items: int, global_batch: int, source: str = "--data") -> int:
    """Optimiser steps in one epoch (incomplete last group dropped); InputError when not even one fits."""
    steps = num_items // global_batch
    if steps < 1:
        raise InputError(source, "", f"{num_items} training items are fewer than one global batch "
                                     f"({global_batch} = batch_size × grad_accumulation × processes)")
    return steps


def epoch_order(num_items: int, seed: int, epoch: int) -> np.ndarray:
    """(num_items,) int64 permutation of the items for ``epoch``."""
    return np.random.default_rng([seed, epoch, 7]).permutation(num_items).astype(np.int64)


def rank_micro_batches(order: np.ndarray, step_in_epoch: int, batch_size: int, accumulation: int, rank: int,
                       world_size: int) -> list[list[int]]:
    """The ``accumulation`` micro-batches (item indices) of ``rank`` for optimiser step ``step_in_epoch``."""
    group = batch_size * accumulation * world_size
    items = order[step_in_epoch * group:(step_in_epoch + 1) * group]
    first = rank * accumulation
    return [items[(first + m) * batch_size:(first + m + 1) * batch_size].tolist() for m in range(accumulation)]
