"""Typed outputs of the cascade network, one dataclass per stage."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor


@dataclass
class StageOutput:
    """What one cascade stage predicts for the reference view.

    Attributes:
        depth: (B, H_s, W_s) final depth of the stage (θ-fusion applied when the model fuses), scene units.
        depth_expectation: (B, H_s, W_s) plain probability-weighted depth over all planes (no fusion), scene units.
        confidence: (B, H_s, W_s) photometric confidence in [0, 1].
        prob_volume: (B, D_s, H_s, W_s) softmax probabilities over hypotheses, summing to 1 per pixel.
        distance_volume: (B, D_s, H_s, W_s) predicted signed distance in (-1, 1) (tanh), or None without the branch.
        hypotheses: (B, D_s, H_s, W_s) hypothesis depths, scene units.
        interval: (B,) spacing between neighbouring hypotheses of this stage, scene units.
        stage: 1, 2 or 3.
        kept_mass: (B, H_s, W_s) probability mass of the planes θ-fusion kept (1 where the stage does not fuse), or
            None without the distance branch.
        dropped: (B, H_s, W_s) bool, pixels left without depth by ``fusion_fallback = "drop"``, or None.
    """

    depth: Tensor
    depth_expectation: Tensor
    confidence: Tensor
    prob_volume: Tensor
    distance_volume: Tensor | None
    hypotheses: Tensor
    interval: Tensor
    stage: int
    kept_mass: Tensor | None = None
    dropped: Tensor | None = None


@dataclass
class MVSOutput:
    """All stages of one forward pass, coarse to fine."""

    stages: tuple[StageOutput, ...]

    @property
    def final(self) -> StageOutput:
        return self.stages[-1]
