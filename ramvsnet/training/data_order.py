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

__all__ = ["check_crop_fits", "epoch_order", "load_training_scenes", "rank_micro_batches", "steps_per_epoch"]

#: Crop sides are multiples of this (``TrainConfig.crop_height``, ``crop_width``).
_CROP_MULTIPLE = 32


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


def check_crop_fits(scenes: list[SceneFolder], crop: tuple[int, int], source: str = "--set") -> None:
    """InputError(``source``, ``crop_height`` or ``crop_width``) unless the (H, W) ``crop`` fits in the images of
    every scene.

    A crop larger than a scene's images would be cut from an enlarged copy: the network would train on
    interpolated pixels at a scale it never meets at inference, and an absurd size (100000) exhausts memory in the
    resize. So crops larger than the native images are refused, naming the smallest scene and the largest crop
    that fits.
    """
    if not scenes:
        return
    for axis, name in enumerate(("crop_height", "crop_width")):
        smallest = min(scenes, key=lambda scene: scene.image_size[axis])
        limit = smallest.image_size[axis]
        if crop[axis] > limit:
            height, width = smallest.image_size
            fits = limit // _CROP_MULTIPLE * _CROP_MULTIPLE
            hint = (f"choose {name} ≤ {fits} (a multiple of {_CROP_MULTIPLE})" if fits
                    else f"no multiple of {_CROP_MULTIPLE} fits")
            raise InputError(source, name, f"{crop[axis]} is larger than the training images of {smallest.name} "
                                           f"({height}×{width}, H×W), which crops are cut from; {hint}")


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
