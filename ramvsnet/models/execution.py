"""How one forward of the cascade runs: the reference path and the fast inference path, behind one interface.

``cascade.py`` and ``cost_volume.py`` say *what* is computed; an :class:`ExecutionPlan`, chosen once per forward
(:func:`choose_plan`, through ``CascadeMVSNet.execution_plan``), says *how*. The algorithm calls the plan at five
points and nowhere else: :meth:`~ExecutionPlan.autocast` around the network, :meth:`~ExecutionPlan.prepare_image`
before the feature pyramid, :meth:`~ExecutionPlan.prepare_features` on its outputs,
:meth:`~ExecutionPlan.build_cost` for each stage's cost volume and :meth:`~ExecutionPlan.prepare_for_unet` on
that cost before the 3D U-Net (and the separate distance network, where there is one).

=====================  ==================================  ====================================================
                       ``"reference"``                     ``"fast"``
=====================  ==================================  ====================================================
used                   whenever autograd is on (training,   eval or train mode without autograd (``ramvsnet
                       any pass with gradients), or when    infer``, ``Predictor.predict``, validation)
                       passed to ``forward(plan=...)``
convolutions           float32 (an outer autocast, e.g.     bf16 autocast when ``inference_precision`` is
                       training AMP, is left in charge)     ``"bf16"``, or ``"auto"`` on a CPU with native bf16
                                                            (AVX-512-BF16/AMX) and the model in eval mode;
                                                            float32 otherwise
sampler                ``grid_sample`` (exact bilinear)     ``warp_sampler``: ``"auto"`` is the fused native
                                                            kernel on the CPU (``fused_cost.py``: exact
                                                            bilinear, warp and aggregation in one pass) where
                                                            it was built, else OpenCV's remap for CPU float32
                                                            features (2–4× faster than grid_sample, weights
                                                            quantised to 1/32 pixel); under
                                                            ``warp_convention = "cascade-stereo"`` it is
                                                            ``grid_sample``; ``"torch"`` / ``"opencv"`` as named
cost volume            one aggregation over all planes of   fused: one native pass over all planes, written in
                       the stage (one autograd graph)       the U-Net's dtype and layout; otherwise a few
                                                            planes at a time (about
                                                            :data:`COST_CHUNK_ELEMENTS` per warped chunk),
                                                            written straight into the U-Net's dtype and layout
layout                 contiguous NCHW / NCDHW              channels-last images and features (oneDNN's 2D
                                                            layout; CPU grid_sample is faster on NHWC input),
                                                            channels-last-3d cost volumes
=====================  ==================================  ====================================================

What does not depend on the plan: warping geometry, cost accumulation (float32 sums), softmax, tanh, θ-fusion,
depth and confidence are float32 in both paths; BatchNorm folding and in-place updates follow autograd, not the
plan (``fpn.py``, ``regularization.py``, ``cost_volume.py``).

Agreement (``tests/models/test_execution_paths.py``: one small network, sharpened so that its probabilities are far
from uniform, through both paths). float32 with the torch sampler, chunked down to one plane per chunk: the same
numbers as the reference up to float32 round-off (bound 5e-5 on P; 1.5e-5 measured, from the two heads run as one
two-channel conv at inference). Chunks are exact
because both aggregations are independent across hypothesis planes (variance per voxel; the adaptive weight net's
kernels span no neighbouring planes). OpenCV's remap: mean |Δ depth| under 5 % of a plane spacing at every stage
(measured ≤ 0.6 %). The fused kernel, float32: probabilities within 1e-4 of the reference (float32 round-off of a
differently ordered projection; ``tests/models/test_fused_cost.py``).
bf16: |Δ P| ≤ 0.1 (measured 0.08) and mean |Δ depth| under 5 % of a plane spacing (≤ 0.9 %).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Literal, Protocol

import torch
from torch import Tensor

from ramvsnet.geometry.warping import Sampler, WarpResult, resolve_sampler
from ramvsnet.models import fused_cost

__all__ = ["COST_CHUNK_ELEMENTS", "Aggregation", "ExecutionPlan", "Precision", "WarpSources", "bf16_supported",
           "choose_plan"]

#: Elements of one warped volume chunk on the fast path (see :meth:`ExecutionPlan.build_cost`): 4 MB of float32.
COST_CHUNK_ELEMENTS = 1 << 20

Precision = Literal["auto", "bf16", "fp32"]
PathName = Literal["reference", "fast"]

#: Warps every source view (1..V−1) into the reference view at the given planes (B, D', H, W) with the given
#: sampler, lazily, one view at a time.
WarpSources = Callable[[Tensor, Sampler], Iterable[WarpResult]]


class Aggregation(Protocol):
    """A cost aggregation (``cost_volume.py``): reference (B, C, H, W) and warps → cost (B, C, D, H, W) float32."""

    def __call__(self, ref: Tensor, warps: Iterable[WarpResult]) -> Tensor: ...


def bf16_supported(device: torch.device | str) -> bool:
    """Whether ``device`` runs bf16 convolutions natively (CPUs with AVX-512-BF16 or AMX; False elsewhere)."""
    if torch.device(device).type != "cpu":
        return False
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


@dataclass(frozen=True)
class ExecutionPlan:
    """How one forward runs; see the module docstring for the two paths.

    Attributes:
        name: ``"reference"`` or ``"fast"`` (descriptive; the fields below decide).
        device_type: the device type autocast is entered for ("cpu", "cuda").
        bf16: convolutions under bf16 autocast, bf16 cost volumes.
        sampler: the sampler passed to the warp (``"torch"``, ``"opencv"`` or ``"auto"``, resolved per feature map
            by ``resolve_sampler``).
        chunk_elements: elements per warped chunk of the cost volume, or None for one whole-stage aggregation.
        channels_last: images and features channels-last, cost volumes channels-last-3d.
        fused: cost volumes from the fused native kernel (``fused_cost.py``) wherever it supports the stage
            (CPU float32 features, aligned warps, variance or adaptive aggregation); other stages as above.
    """

    name: PathName
    device_type: str = "cpu"
    bf16: bool = False
    sampler: Sampler = "torch"
    chunk_elements: int | None = None
    channels_last: bool = False
    fused: bool = False

    @classmethod
    def reference(cls, device: torch.device | str = "cpu") -> ExecutionPlan:
        """float32, grid_sample, whole-stage cost volume, contiguous layouts."""
        return cls("reference", device_type=torch.device(device).type)

    @classmethod
    def fast(cls, device: torch.device | str = "cpu", *, precision: Precision = "auto", sampler: Sampler = "auto",
             convention: str = "aligned", chunk_elements: int = COST_CHUNK_ELEMENTS,
             fused: bool | None = None) -> ExecutionPlan:
        """The inference speed path: bf16 per ``precision``, fused or chunked cost, channels-last layouts.

        Args:
            device: where the forward runs.
            precision: ``"auto"`` (bf16 where :func:`bf16_supported`), ``"bf16"`` or ``"fp32"``.
            sampler: ``"auto"`` (OpenCV's remap where it applies), ``"torch"`` or ``"opencv"``.
            convention: the model's ``warp_convention``; ``"cascade-stereo"`` turns ``"auto"`` into ``"torch"``
                (remap's 1/32-pixel weights move imported models' depth by ~2 % of the range).
            chunk_elements: elements per warped chunk (at least one plane per chunk).
            fused: the fused native kernel; None (default) where it applies: built, on the CPU, ``sampler``
                ``"auto"`` and the aligned convention (a sampler named explicitly runs that sampler).
        """
        device = torch.device(device)
        bf16 = precision == "bf16" or (precision == "auto" and bf16_supported(device))
        if fused is None:
            fused = (sampler == "auto" and convention == "aligned" and device.type == "cpu"
                     and fused_cost.available())
        if sampler == "auto" and convention == "cascade-stereo":
            sampler = "torch"
        return cls("fast", device_type=device.type, bf16=bf16, sampler=sampler, chunk_elements=chunk_elements,
                   channels_last=True, fused=fused)

    # ------------------------------------------------------------------ what the algorithm calls
    def autocast(self) -> AbstractContextManager:
        """The context for the network's layers: bf16 autocast, or nothing (any outer autocast stays in charge)."""
        if self.bf16:
            return torch.autocast(device_type=self.device_type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def prepare_image(self, image: Tensor) -> Tensor:
        """A (B, 3, H, W) image in the layout the feature pyramid's 2D convs run in."""
        return image.contiguous(memory_format=torch.channels_last) if self.channels_last else image

    def prepare_features(self, features: Tensor) -> Tensor:
        """A (B, C, H, W) feature map as the warp samples it: float32 (bf16 would also round the sampling grid),
        channels-last on the fast path (CPU grid_sample and remap read NHWC faster), else contiguous."""
        layout = torch.channels_last if self.channels_last else torch.contiguous_format
        return features.to(torch.float32, memory_format=layout)

    def prepare_for_unet(self, cost: Tensor) -> Tensor:
        """A (B, C, D, H, W) cost volume in the dtype and layout the 3D U-Net runs in: unchanged on the reference
        path; bf16 (under ``bf16``) channels-last-3d on the fast path, oneDNN's preferred layout (a no-op for a cost
        from :meth:`build_cost`, which is built that way)."""
        if not self.channels_last and not self.bf16:
            return cost
        dtype = torch.bfloat16 if self.bf16 else cost.dtype
        layout = torch.channels_last_3d if self.channels_last else torch.contiguous_format
        return cost.to(dtype=dtype, memory_format=layout)

    def build_cost(self, aggregate: Aggregation, ref: Tensor, warp_sources: WarpSources,
                   hypotheses: Tensor) -> Tensor:
        """One stage's cost volume.

        Args:
            aggregate: the stage's aggregation (``cost_volume.py``).
            ref: (B, C, H, W) float32 reference features V₀ (from :meth:`prepare_features`).
            warp_sources: warps the source views at a subset of the planes (see :data:`WarpSources`); a
                :class:`~ramvsnet.models.fused_cost.SourceViews` also gives the fused kernel its views.
            hypotheses: (B, D, H, W) plane depths of the stage, scene units.

        Returns:
            (B, C, D, H, W): from the fused kernel where ``fused`` and it supports the stage (the conv dtype,
            channels-last-3d); float32 contiguous from one aggregation (``chunk_elements`` None); otherwise built
            ``max(1, chunk_elements // (B·C·H·W))`` planes at a time into a volume of the conv dtype (bf16 under
            ``bf16``) and channels-last-3d layout. Chunking keeps the warped features and the running sums in
            cache across the source views (a whole stage streams several 168 MB float32 volumes through memory
            per source view at 512×640), and no full float32 cost volume exists.
        """
        if self.fused and fused_cost.supports(aggregate, warp_sources, ref):
            cost = fused_cost.fused_cost(aggregate, ref, warp_sources, hypotheses,
                                         dtype=torch.bfloat16 if self.bf16 else torch.float32)
            return cost if self.channels_last else cost.contiguous()
        # The reference must share the warped volumes' layout, or every elementwise op falls off its fast path:
        # OpenCV's remap returns channels-last volumes (C innermost), grid_sample contiguous NCDHW ones.
        opencv = resolve_sampler(self.sampler, ref) == "opencv"
        ref = ref.contiguous(memory_format=torch.channels_last if opencv else torch.contiguous_format)
        if self.chunk_elements is None:
            return aggregate(ref, warp_sources(hypotheses, self.sampler))
        b, d, h, w = hypotheses.shape
        c = ref.shape[1]
        dtype = torch.bfloat16 if self.bf16 else torch.float32
        cost = torch.empty((b, d, h, w, c), dtype=dtype, device=hypotheses.device).permute(0, 4, 1, 2, 3)
        if not self.channels_last:
            cost = cost.contiguous()
        step = max(1, self.chunk_elements // (b * c * h * w))
        for start in range(0, d, step):  # a loop over plane chunks: the point of this path (see above)
            stop = min(d, start + step)
            cost[:, :, start:stop] = aggregate(ref, warp_sources(hypotheses[:, start:stop], self.sampler))
        return cost


def choose_plan(device: torch.device | str, *, training: bool, precision: Precision, sampler: Sampler,
                convention: str, chunk_elements: int = COST_CHUNK_ELEMENTS) -> ExecutionPlan:
    """The plan of one forward: the reference path whenever autograd is on, else the fast path.

    Args:
        device: where the forward runs.
        training: the model's mode; training mode stays float32 even without autograd.
        precision, sampler: the model's ``inference_precision`` and ``warp_sampler``.
        convention: the model's ``config.warp_convention``.
        chunk_elements: elements per warped chunk on the fast path.
    """
    if torch.is_grad_enabled():
        return ExecutionPlan.reference(device)
    return ExecutionPlan.fast(device, precision="fp32" if training else precision, sampler=sampler,
                              convention=convention, chunk_elements=chunk_elements)
