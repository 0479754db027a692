"""Deterministic seeding and the RNG state that a checkpoint saves and restores.

Global generators (python ``random``, numpy's legacy global generator, torch CPU and CUDA) are seeded once at the
start of a run from ``seed`` (the same on every rank: identical initial weights; DDP also broadcasts rank 0's) and
rank 0's states are saved in every checkpoint. The data order and the random crops do not use them: they come from
generators seeded by (seed, epoch) (:mod:`ramvsnet.training.data_order`) and by (seed, epoch, item index)
(:class:`ramvsnet.data.dataset.MVSDataset`), so they are the same whatever the number of processes, workers or
interruptions. The model draws no random numbers in training.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["RNGState", "capture_rng", "restore_rng", "seed_everything"]


def seed_everything(seed: int, deterministic: bool = True) -> None:
    """Seeds python, numpy and torch (CPU and CUDA); with ``deterministic`` asks cuDNN for deterministic kernels."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if deterministic:
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True


@dataclass
class RNGState:
    """Global generator states as plain tensors and JSON-able values (no pickles).

    Attributes:
        torch_cpu: (5056,) uint8 torch CPU generator state.
        torch_cuda: one uint8 state per visible CUDA device.
        numpy_keys: (624,) int64 copy of numpy's MT19937 key (uint32 values).
        numpy_meta: [position, has_gauss, cached_gaussian].
        python_state: (625,) int64 python ``random`` Mersenne-Twister words.
        python_meta: [version, gauss_next or None].
    """

    torch_cpu: torch.Tensor
    torch_cuda: list[torch.Tensor]
    numpy_keys: torch.Tensor
    numpy_meta: list
    python_state: torch.Tensor
    python_meta: list


def capture_rng() -> RNGState:
    """The current global generator states."""
    name, keys, pos, has_gauss, cached = np.random.get_state(legacy=True)
    assert name == "MT19937"
    version, words, gauss_next = random.getstate()
    cuda = [s.clone() for s in torch.cuda.get_rng_state_all()] if torch.cuda.is_available() else []
    return RNGState(
        torch_cpu=torch.get_rng_state().clone(),
        torch_cuda=cuda,
        numpy_keys=torch.from_numpy(np.asarray(keys, dtype=np.int64).copy()),
        numpy_meta=[int(pos), int(has_gauss), float(cached)],
        python_state=torch.tensor(words, dtype=torch.int64),
        python_meta=[int(version), gauss_next],
    )


def restore_rng(state: RNGState) -> None:
    """Puts the generators back into ``state``."""
    torch.set_rng_state(state.torch_cpu.to(torch.uint8))
    if state.torch_cuda and torch.cuda.is_available() and len(state.torch_cuda) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all([s.to(torch.uint8) for s in state.torch_cuda])
    pos, has_gauss, cached = state.numpy_meta
    np.random.set_state(("MT19937", state.numpy_keys.numpy().astype(np.uint32), int(pos), int(has_gauss),
                         float(cached)))
    version, gauss_next = state.python_meta
    random.setstate((int(version), tuple(int(w) for w in state.python_state.tolist()), gauss_next))
