"""Process-group setup for ``torchrun``: DDP with gloo on CPU, nccl on CUDA.

Under ``torchrun --nproc_per_node N`` the environment names RANK, WORLD_SIZE and LOCAL_RANK; without them the run is
a single process and every helper here is a no-op.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn

from ramvsnet.devices import TRAIN_DEVICE_KINDS, resolve_device

__all__ = ["TRAIN_DEVICE_KINDS", "DistributedContext", "all_true", "broadcast_module_state", "init_distributed",
           "shutdown_distributed"]


@dataclass(frozen=True)
class DistributedContext:
    """Where this process sits.

    Attributes:
        rank: global rank (0 for a single process).
        world_size: number of processes.
        local_rank: rank on this machine (picks the CUDA device).
        device: this process's device.
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str = "auto") -> DistributedContext:
    """Reads torchrun's environment, picks the device and joins the process group.

    Args:
        device: ``auto`` (CUDA when available), ``cpu``, ``cuda`` or ``cuda:N``.

    Raises:
        InputError: ``--device`` names no device of this machine (see :func:`ramvsnet.devices.resolve_device`).
    """
    resolved = resolve_device(device, kinds=TRAIN_DEVICE_KINDS)
    use_cuda = resolved.type == "cuda"
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if use_cuda:
        # one process may name its GPU (cuda:N); under torchrun every rank takes the GPU of its LOCAL_RANK
        index = resolved.index if resolved.index is not None and world_size == 1 else local_rank
        torch.cuda.set_device(index)
        dev = torch.device("cuda", index)
    else:
        dev = torch.device("cpu")
    if world_size > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    return DistributedContext(rank=rank, world_size=world_size, local_rank=local_rank, device=dev)


def shutdown_distributed(ctx: DistributedContext) -> None:
    if ctx.enabled and dist.is_initialized():
        dist.destroy_process_group()


def all_true(flag: bool, ctx: DistributedContext) -> bool:
    """True when ``flag`` holds on every rank (one all-reduce; the same answer everywhere)."""
    if not ctx.enabled:
        return flag
    value = torch.tensor([1.0 if flag else 0.0], device=ctx.device)
    dist.all_reduce(value, op=dist.ReduceOp.MIN)
    return bool(value.item() > 0.5)


def broadcast_module_state(module: nn.Module, ctx: DistributedContext) -> None:
    """Copies rank 0's buffers (BatchNorm running statistics) to every rank, so all ranks hold one state."""
    if not ctx.enabled:
        return
    for buffer in module.buffers():
        dist.broadcast(buffer.data, src=0)
