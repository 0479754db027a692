"""Fused plane-sweep cost volumes on the CPU: warp, bilinear sampling and aggregation in one native pass.

The reference path (``ramvsnet/geometry/warping.py`` and ``cost_volume.py``) builds every source view's warped
volume, its coordinates and masks, and then aggregates: at 512×640 that streams several volumes of 168 MB through
memory per source view, and it was about 70 % of a CPU forward. The kernel in ``_fused_cost.c`` computes each
voxel's source pixels, bilinear taps and running sums in registers, over all source views, and writes only the cost
(in the 3D U-Net's dtype and channels-last-3d layout). No autograd: this is an inference path, chosen by the
execution plan (``execution.py``) for CPU float32 features under the aligned warp convention.

Same numbers as the reference: the same projection (``M = K_src R K_ref⁻¹``, ``o = K_src t``, float32), the same
validity rule and border tolerance, exact bilinear weights with zero padding (``grid_sample(align_corners=True)``),
the same variance (the reference counts at every voxel) and the same adaptive weights (the weight net's 1×1×1 and
1×3×3 convolutions in float32) under each of the adaptive cost's normalisations (eq. 3's division by the valid
views, or the weighted mean's by the weights' sum, floored or not; ``cost_volume.py``).
``tests/models/test_fused_cost.py`` holds it to the reference within float32 round-off.

The extension is optional (``setup.py``): :func:`available` is False where it was not built, and the plan then
uses the torch path.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from torch import Tensor

from ramvsnet.geometry.warping import (
    BEHIND_EPS,
    BORDER_TOLERANCE,
    Sampler,
    WarpResult,
    homography_warp,
    plane_sweep_matrices,
)
from ramvsnet.models.cost_volume import AdaptiveAggregation, VarianceAggregation
from ramvsnet.models.native_jobs import plane_ranges, run_jobs

# the kernel's code for each AdaptiveAggregation.normalization (NORM_* in _fused_cost.c)
_NORMALIZATION_CODES = {"views": 0, "weights": 1, "weights_floor": 2}

try:
    from ramvsnet.models import _fused_cost as _kernels
except ImportError:  # not built (no C compiler at install time): the torch path serves
    _kernels = None

__all__ = ["SourceViews", "available", "fused_cost", "supports"]

def available() -> bool:
    """Whether the native kernels were built and import."""
    return _kernels is not None


@dataclass(frozen=True)
class SourceViews:
    """The views of one stage that a cost volume is built from, and their lazy warps.

    Attributes:
        features: V feature maps (B, C, Hs, Ws) float32; index 0 is the reference view.
        intrinsics: (B, V, 3, 3) intrinsics of the feature maps (scaled for the stage's stride).
        extrinsics: (B, V, 4, 4) world→camera.
        convention: the model's warp convention (``"aligned"`` or ``"cascade-stereo"``).
        row_offset: the reference features (and the planes warped with them) are rows [row_offset, row_offset + H)
            of the reference view whose camera ``intrinsics[:, 0]`` is (a row tile, ``tiling.py``); 0 for the
            whole view.
    """

    features: list[Tensor]
    intrinsics: Tensor
    extrinsics: Tensor
    convention: str = "aligned"
    row_offset: int = 0

    def reference_intrinsics(self) -> Tensor:
        """(B, 3, 3) the camera of the reference features as given: the principal row moved by ``row_offset``."""
        k = self.intrinsics[:, 0]
        if self.row_offset:
            k = k.clone()
            k[:, 1, 2] -= self.row_offset
        return k

    def __call__(self, hypotheses: Tensor, sampler: Sampler) -> Iterator[WarpResult]:
        """Warps each source view (1..V−1) at ``hypotheses`` (B, D, H, W), lazily, one view at a time."""
        k_ref = self.reference_intrinsics()
        for v in range(1, len(self.features)):
            yield homography_warp(self.features[v], self.intrinsics[:, v], self.extrinsics[:, v],
                                  k_ref, self.extrinsics[:, 0], hypotheses, sampler=sampler,
                                  convention=self.convention)


def supports(aggregation: object, sources: object, ref: Tensor) -> bool:
    """Whether :func:`fused_cost` computes this stage: kernels built, a variance or adaptive aggregation (any of
    its normalisations) with at most 16 hidden channels, aligned warps of CPU float32 features without autograd,
    at most 64 source views and 256 channels."""
    if _kernels is None or not isinstance(sources, SourceViews) or sources.convention != "aligned":
        return False
    if not isinstance(aggregation, (VarianceAggregation, AdaptiveAggregation)):
        return False
    if isinstance(aggregation, AdaptiveAggregation) and (aggregation.project.out_channels > 16
                                                         or aggregation.normalization not in _NORMALIZATION_CODES):
        return False
    feats = sources.features
    grad = torch.is_grad_enabled() and (ref.requires_grad or any(f.requires_grad for f in feats))
    return (not grad and ref.device.type == "cpu" and ref.dtype == torch.float32 and ref.shape[1] <= 256
            and 2 <= len(feats) <= 65 and all(f.dtype == torch.float32 and f.device.type == "cpu" for f in feats))


def _geometry(sources: SourceViews) -> Tensor:
    """(B, V−1, 12) float32: per source view M = K_src R K_ref⁻¹ (row-major) and o = K_src t, for the whole
    reference view (the kernel adds ``row_offset`` to a tile's row numbers)
    (:func:`~ramvsnet.geometry.warping.plane_sweep_matrices`, as the reference warp computes them).

    Always float32: the forward runs under bf16 autocast on CPUs with native bf16, which would round these matrix
    products to bf16 (pixel errors of several pixels at 512×640)."""
    k = sources.intrinsics.to(torch.float32)
    ext = sources.extrinsics.to(torch.float32)
    rows = []
    with torch.autocast(device_type="cpu", enabled=False):
        for v in range(1, len(sources.features)):
            m, o = plane_sweep_matrices(k[:, v], ext[:, v], k[:, 0], ext[:, 0])
            rows.append(torch.cat([m.reshape(-1, 9), o.reshape(-1, 3)], dim=1))
    return torch.stack(rows, dim=1).contiguous()


def fused_cost(aggregation: VarianceAggregation | AdaptiveAggregation, ref: Tensor, sources: SourceViews,
               hypotheses: Tensor, dtype: torch.dtype = torch.float32, threads: int | None = None) -> Tensor:
    """One stage's cost volume in one native pass (see the module docstring); only where :func:`supports`.

    Args:
        aggregation: the stage's aggregation (its weights, for the adaptive one).
        ref: (B, C, H, W) float32 reference features (``sources.features[0]``, any layout).
        sources: the stage's views.
        hypotheses: (B, D, H, W) plane depths, scene units.
        dtype: the cost's dtype, ``torch.float32`` or ``torch.bfloat16`` (rounded to nearest even).
        threads: worker threads over plane ranges (default ``torch.get_num_threads()``).

    Returns:
        (B, C, D, H, W) cost in ``dtype``, channels-last-3d.
    """
    if _kernels is None:
        raise RuntimeError("the fused cost kernels were not built (see setup.py)")
    if dtype not in (torch.float32, torch.bfloat16):
        raise ValueError(f"fused cost volumes are float32 or bfloat16, not {dtype}")
    b, c, h, w = ref.shape
    d = hypotheses.shape[1]
    hs, ws = sources.features[1].shape[-2:]
    if any(f.shape[-2:] != (hs, ws) for f in sources.features[1:]):
        raise ValueError("fused cost volumes need source feature maps of one size")
    ref_hwc = ref.permute(0, 2, 3, 1).contiguous()  # (B, H, W, C): a view for channels-last input
    src_hwc = [f.permute(0, 2, 3, 1).contiguous() for f in sources.features[1:]]
    planes = hypotheses.to(torch.float32).contiguous()
    geometry = _geometry(sources)
    out = torch.empty((b, d, h, w, c), dtype=dtype)
    net_args: tuple = ()
    if isinstance(aggregation, AdaptiveAggregation):
        k = aggregation.project.out_channels
        project = aggregation.project.weight.detach().to(torch.float32).reshape(k, c).contiguous()  # (K, C)
        project_b = aggregation.project.bias.detach().to(torch.float32).contiguous()
        conv_w = aggregation.weight_conv.weight.detach().to(torch.float32).reshape(k, 3, 3).contiguous()
        conv_b = float(aggregation.weight_conv.bias.detach()[0])
        net_args = (project.data_ptr(), project_b.data_ptr(), conv_w.data_ptr(), conv_b, k,
                    _NORMALIZATION_CODES[aggregation.normalization])
        kernel = _kernels.adaptive
    else:
        kernel = _kernels.variance
    bf16 = int(dtype == torch.bfloat16)
    item = out.element_size()
    jobs = []
    for i in range(b):
        srcs = tuple(s[i].data_ptr() for s in src_hwc)
        for d0, d1 in plane_ranges(d, threads or torch.get_num_threads()):
            jobs.append((ref_hwc[i].data_ptr(), srcs, geometry[i].data_ptr(), planes[i].data_ptr(),
                         out.data_ptr() + i * d * h * w * c * item, bf16, h, w, c, hs, ws, d, d0, d1, BEHIND_EPS,
                         BORDER_TOLERANCE, int(sources.row_offset), *net_args))
    run_jobs(kernel, jobs, threads or torch.get_num_threads())
    return out.permute(0, 4, 1, 2, 3)  # the tensors whose addresses the kernel read were locals until here
