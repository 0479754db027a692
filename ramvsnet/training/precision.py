"""Mixed precision for training: autocast on CUDA only; CPU training stays float32.

bf16 Conv3d backward in this torch's CPU kernels crashes or hangs from about 500k voxels, so CPU training never
autocasts. On CUDA ``auto`` picks bf16 where the GPU supports it, else fp16 with a GradScaler.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch

from ramvsnet.errors import InputError
from ramvsnet.training.config import AmpMode

__all__ = ["Precision", "resolve_precision"]


@dataclass(frozen=True)
class Precision:
    """The autocast dtype (None = float32) and whether fp16 loss scaling is used."""

    dtype: torch.dtype | None
    device_type: str

    @property
    def uses_scaler(self) -> bool:
        return self.dtype == torch.float16

    @property
    def name(self) -> str:
        return {None: "fp32", torch.bfloat16: "bf16", torch.float16: "fp16"}[self.dtype]

    def autocast(self) -> contextlib.AbstractContextManager:
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device_type, dtype=self.dtype)

    def scaler(self) -> torch.amp.GradScaler | None:
        return torch.amp.GradScaler(self.device_type) if self.uses_scaler else None


def resolve_precision(mode: AmpMode, device: torch.device) -> Precision:
    """The precision of ``mode`` on ``device``; InputError for bf16/fp16 on a CPU."""
    if device.type != "cuda":
        if mode in ("bf16", "fp16"):
            raise InputError("--set", "amp", f"{mode} autocast is CUDA-only; CPU training runs in float32 "
                                             "(use amp=auto or amp=off)")
        return Precision(None, device.type)
    if mode == "off":
        return Precision(None, "cuda")
    if mode == "bf16" or (mode == "auto" and torch.cuda.is_bf16_supported()):
        return Precision(torch.bfloat16, "cuda")
    return Precision(torch.float16, "cuda")
