"""3D convs (+ ReLU) at CPU float32 inference through oneDNN, where torch's dispatcher would pick its slow path.

``F.conv3d`` and ``F.conv_transpose3d`` choose oneDNN for float32 CPU tensors only when a heuristic made for 2D
convolutions holds; for a 5D input it reads N·C·D·H > 20480 (or batch > 1, or kernels larger than 3). The deeper
levels of the cost U-Net miss it, and so do the heads wherever D·H·b ≤ 20480 (stage 3 of any view up to 320 rows,
or a row tile of one): at 512×640 the stage-3 U-Net's second level, (1, 16, 4, 256, 320), gives 16384, and torch
runs its reference ``slow_conv3d`` (im2col + GEMM), about 30× slower than oneDNN on that layer
(2.1 s against 72 ms on a 2-core EPYC), and ``slow_conv_transpose3d`` about 6× slower. Under bf16 autocast torch
always takes oneDNN, so this only matters for float32 inference: every CPU without native bf16.

The two functions call oneDNN's fused conv + ReLU (``torch.ops.mkldnn._convolution_pointwise`` and
``_convolution_transpose_pointwise``, the kernels torch's own inductor emits for this pattern) where they apply:
CPU, float32 input and weight, no autocast and no autograd. Anywhere else they are ``F.conv3d`` /
``F.conv_transpose3d`` followed by an in-place ReLU. Same numbers up to float32 round-off
(``tests/models/test_native_conv.py``). The heads' convs with one or two outputs go to a native kernel of
their own instead (``head_conv.py``).
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch import Tensor

from ramvsnet.models import head_conv

__all__ = ["conv3d", "conv3d_relu", "conv_transpose3d_relu", "onednn_available", "torch_dispatch"]


def _op(name: str):
    try:
        return getattr(torch.ops.mkldnn, name)
    except (AttributeError, RuntimeError):
        return None


_CONV = _op("_convolution_pointwise")
_DECONV = _op("_convolution_transpose_pointwise")


def onednn_available() -> bool:
    """Whether this torch build has oneDNN and its fused conv + ReLU kernels."""
    return torch.backends.mkldnn.is_available() and _CONV is not None and _DECONV is not None


#: False inside :func:`torch_dispatch`: every conv goes through torch's own dispatch (a per-context switch).
_NATIVE = contextvars.ContextVar("ramvsnet_native_conv", default=True)


@contextlib.contextmanager
def torch_dispatch() -> Iterator[None]:
    """Within this block the functions below call torch's own ``F.conv3d`` / ``F.conv_transpose3d`` everywhere
    (the path before this module, for benchmarks and comparisons); outside it, nothing changes."""
    token = _NATIVE.set(False)
    try:
        yield
    finally:
        _NATIVE.reset(token)


def _applies(x: Tensor, weight: Tensor) -> bool:
    return (_NATIVE.get() and x.device.type == "cpu" and x.dtype == torch.float32 and weight.dtype == torch.float32
            and not torch.is_autocast_enabled("cpu") and not torch.is_grad_enabled() and onednn_available())


def _triple(value: int | tuple[int, ...]) -> list[int]:
    return [value] * 3 if isinstance(value, int) else list(value)


def conv3d_relu(x: Tensor, weight: Tensor, bias: Tensor | None, stride: int | tuple[int, int, int],
                padding: int | tuple[int, int, int]) -> Tensor:
    """ReLU(conv3d(x)) for x (B, C_in, D, H, W), weight (C_out, C_in, kD, kH, kW); the output keeps x's layout."""
    if _applies(x, weight):
        return _CONV(x, weight, bias, _triple(padding), _triple(stride), [1, 1, 1], 1, "relu", [], "")
    return F.relu_(F.conv3d(x, weight, bias, stride, padding))


def conv3d(x: Tensor, weight: Tensor, bias: Tensor | None, stride: int | tuple[int, int, int],
           padding: int | tuple[int, int, int]) -> Tensor:
    """conv3d(x) without an activation (the heads), through oneDNN where :func:`conv3d_relu` would take it.

    A 3×3×3 conv (stride 1, padding 1) with one or two output channels goes to the native kernel of
    :mod:`~ramvsnet.models.head_conv` where it applies (output contiguous); oneDNN wastes most of each vector on
    so few outputs."""
    if _applies(x, weight):
        if (_triple(stride) == [1, 1, 1] and _triple(padding) == [1, 1, 1]
                and head_conv.supports(x, weight)):
            return head_conv.head_conv3d(x, weight, bias)
        return _CONV(x, weight, bias, _triple(padding), _triple(stride), [1, 1, 1], 1, "none", [], "")
    return F.conv3d(x, weight, bias, stride, padding)


def conv_transpose3d_relu(x: Tensor, weight: Tensor, bias: Tensor | None, stride: int | tuple[int, int, int],
                          padding: int | tuple[int, int, int],
                          output_padding: int | tuple[int, int, int]) -> Tensor:
    """ReLU(conv_transpose3d(x)) for weight (C_in, C_out, kD, kH, kW); the output keeps x's layout."""
    if _applies(x, weight):
        return _DECONV(x, weight, bias, _triple(padding), _triple(output_padding), _triple(stride), [1, 1, 1], 1,
                       "relu", [], "")
    return F.relu_(F.conv_transpose3d(x, weight, bias, stride, padding, output_padding))
