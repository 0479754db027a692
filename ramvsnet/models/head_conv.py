"""The heads' 3×3×3 convolution (one or two output channels) on the CPU, through ``_head_conv.c``.

oneDNN blocks a conv's output channels by the vector width, so the probability head (one output) and the fused
probability + distance heads (two) waste most of each vector: at 512×640 they took about 0.6 CPU-s of a forward on
a 2-core EPYC. The native kernel fills the vectors with the trunk's input channels instead (channels-last-3d,
a multiple of 8). Same numbers as ``F.conv3d(padding=1)`` up to float32 round-off (``tests/models/test_head_conv.py``).

Inference only (no autograd), CPU float32; the extension is optional (``setup.py``), :func:`supports` says where it
applies and callers keep their oneDNN path for everything else.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ramvsnet.models.native_jobs import plane_ranges, run_jobs

try:
    from ramvsnet.models import _head_conv as _kernel
except ImportError:  # not built (no C compiler at install time): callers use oneDNN
    _kernel = None

__all__ = ["available", "head_conv3d", "supports"]

#: The kernel's limits: input channels a multiple of 8 up to 64, one or two outputs.
MAX_CHANNELS = 64
MAX_OUTPUTS = 2


def available() -> bool:
    """Whether the native kernel was built and imports."""
    return _kernel is not None


def supports(trunk: Tensor, weight: Tensor) -> bool:
    """Whether :func:`head_conv3d` computes ``conv3d(trunk, weight, padding=1)``: kernel built, no autograd, CPU
    float32 trunk (B, C, D, H, W) and weight (O, C, 3, 3, 3) with C a multiple of 8 up to 64 and O ≤ 2."""
    if _kernel is None or trunk.dim() != 5 or weight.dim() != 5:
        return False
    if torch.is_grad_enabled() and (trunk.requires_grad or weight.requires_grad):
        return False
    c = trunk.shape[1]
    return (trunk.device.type == "cpu" and trunk.dtype == torch.float32 and weight.dtype == torch.float32
            and tuple(weight.shape[1:]) == (c, 3, 3, 3) and 1 <= weight.shape[0] <= MAX_OUTPUTS
            and c % 8 == 0 and 8 <= c <= MAX_CHANNELS and trunk.numel() > 0)


def head_conv3d(trunk: Tensor, weight: Tensor, bias: Tensor | None = None, threads: int | None = None) -> Tensor:
    """``F.conv3d(trunk, weight, bias, padding=1)`` for the heads; only where :func:`supports`.

    Args:
        trunk: (B, C, D, H, W) float32, any layout (channels-last-3d, the U-Net's, is used as it is).
        weight: (O, C, 3, 3, 3), O ∈ {1, 2}; bias: (O,) or None.
        threads: worker threads over plane ranges (default ``torch.get_num_threads()``).

    Returns:
        (B, O, D, H, W) float32, contiguous.
    """
    if _kernel is None:
        raise RuntimeError("the head conv kernel was not built (see setup.py)")
    b, c, d, h, w = trunk.shape
    o = weight.shape[0]
    voxels = trunk.permute(0, 2, 3, 4, 1).contiguous()  # (B, D, H, W, C): a view for channels-last-3d input
    taps = weight.detach().to(torch.float32).permute(2, 3, 4, 0, 1).contiguous()  # (3, 3, 3, O, C)
    shift = (torch.zeros(o) if bias is None else bias.detach().to(torch.float32)).contiguous()
    out = torch.empty((b, o, d, h, w), dtype=torch.float32)
    item = out.element_size()
    workers = threads or torch.get_num_threads()
    jobs = [(voxels[i].data_ptr(), taps.data_ptr(), shift.data_ptr(), out.data_ptr() + i * o * d * h * w * item,
             d, h, w, c, o, d0, d1) for i in range(b) for d0, d1 in plane_ranges(d, workers)]
    run_jobs(_kernel.conv, jobs, workers)
    return out  # the tensors whose addresses the kernel read were locals until here
