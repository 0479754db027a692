"""Cost-volume aggregation over views: CasMVSNet's variance and the paper's adaptive aggregation (eq. 3).

Both take the reference features V₀ (B, C, H, W) and an iterable of :class:`~ramvsnet.geometry.warping.WarpResult`,
one per source view, and return the cost volume (B, C, D, H, W) in float32. They compute the cost only: how a
forward runs them (all planes at once or a few at a time, which sampler, bf16 autocast, layouts) is the execution
plan's business (``execution.py``); nothing here depends on it.

Accumulation: source views are consumed one at a time and added into running sums, so peak memory is that of a few
volumes whatever the number of views N (the caller passes a generator that warps each source lazily). This is the
one loop left, over views: a batched warp of all N − 1 sources would hold N − 1 volumes at once (4 × 168 MB at
stage 1 for N = 5 at 512×640), which is what the loop avoids. There is no loop over pixels or hypotheses.

Masking of invalid warps (``WarpResult.valid`` False: behind the source camera or outside its image): such a view
contributes nothing at that voxel, and averages divide by the number of views that are valid there:

- variance: the variance over the reference and the valid sources only (the reference always counts, so a voxel
  with no valid source gets variance 0); this relies on the warp's features being exactly 0 where invalid;
- adaptive: C = Σᵢ vᵢ Wᵢ ⊙ (Vᵢ − V₀)² / max(Σᵢ vᵢ, 1), with vᵢ the validity; where all N − 1 sources are valid this
  is exactly eq. (3), C = Σᵢ 1/(N − 1) Wᵢ ⊙ (Vᵢ − V₀)².
- adaptive, normalised by the weights (``normalization="weights"``, not the paper's): C = Σᵢ vᵢ Wᵢ ⊙ (Vᵢ − V₀)² /
  max(Σᵢ vᵢ Wᵢ, ε), a weighted mean of the squared differences. Eq. (3) scales the cost of a voxel by its mean
  weight as well as weighting the views; this form keeps only the preference between views, so the cost's scale
  is the variance's whatever the weights (an ablation switch, ``ModelConfig.adaptive_normalization``). With one
  source view (a stereo pair) it is (V₁ − V₀)² and the weights have no effect at all.
- adaptive, floored (``normalization="weights_floor"``, not the paper's either): C = Σᵢ vᵢ Wᵢ ⊙ (Vᵢ − V₀)² /
  max(Σᵢ vᵢ Wᵢ, Σᵢ vᵢ / 2, ε). Where the views' mean weight is at least ½ it is the weighted mean; below, it is
  eq. (3) doubled, so a voxel where every view gets a low weight keeps a low cost, and a pair keeps its weight.

Without the mask, the zero features of an invalid warp would look like a strong mismatch (variance driven by V₀²) at
the image borders and behind the source camera.

Numerics: accumulators are float32 even under bf16 autocast (E[V²] − E[V]² as CasMVSNet computes it; features are
O(1), so float32 cancellation stays far below the variances that matter). Without autograd (inference) the sums are
updated in place, so a stage holds three volumes (the current warp and two sums) for variance and two (the warp,
reused in place for (Vᵢ − V₀)², and the sum) for adaptive aggregation.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import Tensor, nn

from ramvsnet.geometry.warping import WarpResult
from ramvsnet.models.config import ADAPTIVE_NORMALIZATIONS

_MIN_WEIGHT_SUM = 1e-6  # the weights-normalised cost's floor on Σ vᵢ Wᵢ (0 only where no source view is valid)


def _difference(ref: Tensor, warp: WarpResult) -> tuple[Tensor, Tensor]:
    """dᵢ = Vᵢ − V₀ as float32 (unmasked), and vᵢ as float32 (B, 1, D, H, W).

    Without autograd the warped volume is reused in place (no new volume).
    """
    feats = warp.features
    valid = warp.valid.unsqueeze(1).to(torch.float32)
    ref5 = ref.unsqueeze(2).to(torch.float32)  # (B, C, 1, H, W), broadcast over D
    if feats.dtype == torch.float32 and not (torch.is_grad_enabled() and (feats.requires_grad or ref.requires_grad)):
        return feats.sub_(ref5), valid
    return feats.to(torch.float32) - ref5, valid


def _check_ref(ref: Tensor) -> None:
    if ref.dim() != 4:
        raise ValueError(f"reference features must be (B, C, H, W), got {tuple(ref.shape)}")


class VarianceAggregation(nn.Module):
    """CasMVSNet's cost: per-channel variance over the reference and the valid source views (no parameters).

    Accumulates Σ Vᵢ and Σ Vᵢ² over the reference and the sources; the warp's features are exactly 0 where invalid
    (the :class:`WarpResult` contract), so invalid views drop out of both sums without a mask pass, and only the
    per-voxel count n = 1 + Σᵢ vᵢ needs the mask: var = Σ Vᵢ²/n − (Σ Vᵢ/n)² (float32, clamped at 0).
    """

    def forward(self, ref: Tensor, warps: Iterable[WarpResult]) -> Tensor:
        """Args:
            ref: (B, C, H, W) reference features V₀.
            warps: one WarpResult per source view, features (B, C, D, H, W) (0 where invalid), valid (B, D, H, W).

        Returns:
            (B, C, D, H, W) float32 variance, ≥ 0.
        """
        _check_ref(ref)
        ref5 = ref.unsqueeze(2).to(torch.float32)  # (B, C, 1, H, W), broadcast over D
        total: Tensor | None = None
        total_sq: Tensor | None = None
        count: Tensor | None = None
        for warp in warps:
            feats = warp.features.to(torch.float32)
            valid = warp.valid.unsqueeze(1)
            grad = torch.is_grad_enabled() and (feats.requires_grad or ref.requires_grad)
            if total is None and not grad:
                # Without autograd the first warp becomes the running sum in place: one new volume (Vᵢ²), not
                # three (fresh outputs cost 3-6× an in-place update here: their memory is cold in cache).
                total_sq = feats.square().addcmul_(ref5, ref5)
                total = feats.add_(ref5)
                count = valid.to(torch.float32) + 1.0  # the reference counts at every voxel
            elif total is None:
                total = feats + ref5
                total_sq = torch.addcmul(ref5 * ref5, feats, feats)
                count = valid.to(torch.float32) + 1.0
            elif grad:
                total = total + feats
                total_sq = torch.addcmul(total_sq, feats, feats)
                count = count + valid
            else:
                total.add_(feats)
                total_sq.addcmul_(feats, feats)
                count.add_(valid)
            del feats, valid, warp
        if total is None:
            raise ValueError("variance aggregation needs at least one source view")
        if torch.is_grad_enabled() and total.requires_grad:
            mean = total / count
            return (total_sq / count - mean * mean).clamp_min(0.0)
        mean = total.div_(count)
        return total_sq.div_(count).sub_(mean.square_()).clamp_min_(0.0)


class AdaptiveAggregation(nn.Module):
    """The paper's eq. (3): C = Σᵢ 1/(N − 1) Wᵢ ⊙ (Vᵢ − V₀)², with pixel-wise (voxel-wise) weights Wᵢ ∈ (0, 1).

    Wᵢ is predicted from (Vᵢ − V₀)² by a light 3D network: a 1×1×1 conv (C → ``hidden``) and a ReLU, masked to the
    valid voxels, then a 1×3×3 conv (``hidden`` → 1, spatial context within each hypothesis plane) and a sigmoid;
    the one weight channel is broadcast over the C feature channels. The sizes are ours (the paper only says "a few
    3D conv layers"); they keep the cost to a few percent of the network. The kernel spans no neighbouring planes,
    so each plane's weight depends on that plane only: the cost volume can be built a few planes at a time
    (``ExecutionPlan.build_cost``) exactly. The 1×1×1 conv runs as a float32 matrix product on the
    (B, C, D·H·W) layout of the warped volume, which needs no layout or dtype copy of the C-channel volume.

    Args:
        channels: feature channels C of the stage.
        hidden: channels of the weight network's hidden layer.
        normalization: ``"views"`` (eq. 3: divide by the number of valid source views), ``"weights"`` (divide by
            the sum of their weights) or ``"weights_floor"`` (by that sum, floored at half the valid views); see
            the module docstring.
    """

    def __init__(self, channels: int, hidden: int = 4, normalization: str = "views") -> None:
        super().__init__()
        if normalization not in ADAPTIVE_NORMALIZATIONS:
            raise ValueError(f"unknown adaptive normalization {normalization!r}")
        self.normalization = normalization
        self.project = nn.Conv3d(channels, hidden, 1)
        self.weight_conv = nn.Conv3d(hidden, 1, (1, 3, 3), padding=(0, 1, 1))

    def view_weights(self, squared_difference: Tensor, valid: Tensor | None = None) -> Tensor:
        """Wᵢ from (Vᵢ − V₀)².

        Args:
            squared_difference: (B, C, D, H, W) float32.
            valid: (B, 1, D, H, W) float 0/1 mask of the view's valid voxels, or None (all valid).

        Returns:
            (B, 1, D, H, W) float32 in (0, 1).
        """
        b, c, d, h, w = squared_difference.shape
        inference = not torch.is_grad_enabled()
        with torch.autocast(device_type=squared_difference.device.type, enabled=False):
            weight = self.project.weight.view(1, -1, c).to(torch.float32).expand(b, -1, -1)
            bias = self.project.bias.to(torch.float32).view(1, -1, 1).expand(b, -1, 1)
            hidden = torch.baddbmm(bias, weight, squared_difference.reshape(b, c, d * h * w))  # (B, k, D·H·W)
            hidden = (hidden.relu_() if inference else hidden.relu()).view(b, -1, d, h, w)
            if valid is not None:
                hidden = hidden.mul_(valid) if inference else hidden * valid
        # The 1×3×3 conv reads the float32 hidden layer as it is (autocast casts it): a copy into channels-last-3d
        # first is slower for this 4-channel layer and gives the same values.
        return torch.sigmoid(self.weight_conv(hidden).to(torch.float32))

    def forward(self, ref: Tensor, warps: Iterable[WarpResult]) -> Tensor:
        """Args:
            ref: (B, C, H, W) reference features V₀.
            warps: one WarpResult per source view, features (B, C, D, H, W), valid (B, D, H, W).

        Returns:
            (B, C, D, H, W) float32 aggregated cost, ≥ 0.
        """
        _check_ref(ref)
        total: Tensor | None = None
        count: Tensor | None = None  # Σ vᵢ for "views", Σ vᵢ Wᵢ otherwise
        valid_count: Tensor | None = None  # Σ vᵢ, kept besides for "weights_floor"
        floored = self.normalization == "weights_floor"
        for warp in warps:
            # Invalid voxels are masked in the weight net's hidden layer and in the weight itself, so the
            # C-channel difference needs no mask of its own.
            diff, valid = _difference(ref, warp)
            grad = torch.is_grad_enabled() and diff.requires_grad
            sq = diff * diff if grad else diff.square_()
            del diff
            weighted = self.view_weights(sq, valid)
            weighted = weighted * valid if grad else weighted.mul_(valid)
            share = valid if self.normalization == "views" else weighted  # what the sum is divided by
            if total is None:
                count = share
                valid_count = valid if floored else None
                total = sq * weighted if grad else sq.mul_(weighted)
            else:
                total = total + sq * weighted if grad else total.addcmul_(sq, weighted)
                count = count + share
                if floored:
                    valid_count = valid_count + valid
            del sq, weighted, valid, share
        if total is None:
            raise ValueError("adaptive aggregation needs at least one source view")
        if floored:
            count = torch.maximum(count, 0.5 * valid_count)
        count = count.clamp_min(1.0 if self.normalization == "views" else _MIN_WEIGHT_SUM)
        return total / count if torch.is_grad_enabled() and total.requires_grad else total.div_(count)


def build_aggregation(kind: str, channels: int, normalization: str = "views") -> nn.Module:
    """``"variance"`` → :class:`VarianceAggregation`, ``"adaptive"`` → :class:`AdaptiveAggregation` (C channels,
    ``normalization`` as there)."""
    if kind == "variance":
        return VarianceAggregation()
    if kind == "adaptive":
        return AdaptiveAggregation(channels, normalization=normalization)
    raise ValueError(f"unknown aggregation {kind!r}")
