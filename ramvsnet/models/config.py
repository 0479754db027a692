"""Configuration of the cascade network: one frozen dataclass, one field per ablation switch.

The paper's ablation (PAPER.md, "Ablation") maps onto single fields:

=====================================  ===============================================================
row                                    config
=====================================  ===============================================================
Baseline (CasMVSNet)                   ``ModelConfig.casmvsnet()``: no distance branch, no fusion, variance
Two-branch, without fusion             ``replace(ModelConfig.ramvsnet(), fusion=False)``
Two-branch, with fusion                ``ModelConfig.ramvsnet()``
Two-branch, with fusion, + RFP         ``replace(ModelConfig.ramvsnet(), rfp=True)``
variance vs adaptive aggregation       ``aggregation="variance"`` / ``"adaptive"``
θ sweep                                ``theta`` (or the ``theta`` argument at inference time)
=====================================  ===============================================================

Training note: with ``fusion_in_training=False`` (the default) the training forward pass uses the plain expectation
over all planes for ``StageOutput.depth``, so that every plane of the probability volume receives a gradient from the
depth loss (θ-fusion zeroes the gradient of the planes it drops, and early in training the distance branch is still
noise, so it would drop planes at random). θ-fusion is applied in eval mode only (``model.eval()``). Set
``fusion_in_training=True`` to fuse in training too.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

from ramvsnet.errors import InputError
from ramvsnet.io.json_object import parse_json_object

Aggregation = Literal["variance", "adaptive"]
_AGGREGATIONS = ("variance", "adaptive")
FusionStages = Literal["all", "last"]
FUSION_STAGES = ("all", "last")


@dataclass(frozen=True)
class ModelConfig:
    """Every architectural choice of :class:`ramvsnet.models.cascade.CascadeMVSNet`.

    Attributes:
        num_hypotheses: depth planes per stage, coarse to fine (paper: 64, 32, 8).
        interval_ratios: plane spacing of each stage in units of the base interval (paper: 4, 2, 1). Stage 1 spans
            [depth_min, depth_max] with ``num_hypotheses[0]`` planes, whatever its ratio; the ratio of stage 1 is kept
            for completeness and used by ``ramvsnet.geometry.hypotheses.base_interval``.
        feature_channels: FPN output channels at 1/4, 1/2 and 1 of the input (paper: 32, 16, 8).
        distance_branch: predict the signed-distance volume S (tanh) next to the probability volume.
        fusion: compute the final depth of every stage by θ-fusion of P and S (needs ``distance_branch``).
        theta: fusion threshold on |S|, in (0, 1]; 1 keeps every plane (paper: 0.1).
        fusion_stages: where θ-fusion replaces the expectation: ``"all"`` stages (each later stage is centred on
            the fused depth) or only the ``"last"`` (earlier stages use the plain expectation, so θ changes only
            the final depth; the paper's Algorithm 1 speaks of "the final depth" and leaves this open).
        rfp: use the Recursive Feature Pyramid (DetectoRS) feature extractor instead of the plain FPN.
        aggregation: ``"variance"`` (CasMVSNet) or ``"adaptive"`` (the paper's eq. 3, learned pixel-wise weights).
        unet_base_channels: channels of the first level of the 3D U-Net (CasMVSNet: 8, then 16, 32, 64).
        fusion_in_training: also fuse in training mode (default False, see the module docstring).
    """

    num_hypotheses: tuple[int, ...] = (64, 32, 8)
    interval_ratios: tuple[float, ...] = (4.0, 2.0, 1.0)
    feature_channels: tuple[int, ...] = (32, 16, 8)
    distance_branch: bool = True
    fusion: bool = True
    theta: float = 0.1
    fusion_stages: FusionStages = "all"
    rfp: bool = False
    aggregation: Aggregation = "adaptive"
    unet_base_channels: int = 8
    fusion_in_training: bool = False

    def __post_init__(self) -> None:
        src = "ModelConfig"
        # Normalise sequences to tuples (JSON gives lists) without breaking frozenness.
        for name in ("num_hypotheses", "interval_ratios", "feature_channels"):
            value = getattr(self, name)
            if not isinstance(value, (tuple, list)):
                raise InputError(src, name, f"must be a sequence of 3 numbers, got {value!r}")
            object.__setattr__(self, name, tuple(value))
        if len(self.num_hypotheses) != 3:
            raise InputError(src, "num_hypotheses", f"needs one entry per stage (3), got {self.num_hypotheses}")
        if any((not isinstance(n, int)) or isinstance(n, bool) or n < 2 for n in self.num_hypotheses):
            raise InputError(src, "num_hypotheses", f"each stage needs an integer ≥ 2, got {self.num_hypotheses}")
        if len(self.interval_ratios) != 3 or any(float(r) <= 0 for r in self.interval_ratios):
            raise InputError(src, "interval_ratios", f"needs 3 positive numbers, got {self.interval_ratios}")
        object.__setattr__(self, "interval_ratios", tuple(float(r) for r in self.interval_ratios))
        if len(self.feature_channels) != 3 or any(
            (not isinstance(c, int)) or isinstance(c, bool) or c < 1 for c in self.feature_channels
        ):
            raise InputError(src, "feature_channels", f"needs 3 positive integers, got {self.feature_channels}")
        if not (0.0 < float(self.theta) <= 1.0):
            raise InputError(src, "theta", f"must lie in (0, 1], got {self.theta}")
        object.__setattr__(self, "theta", float(self.theta))
        if self.aggregation not in _AGGREGATIONS:
            raise InputError(src, "aggregation", f"must be one of {_AGGREGATIONS}, got {self.aggregation!r}")
        if self.fusion_stages not in FUSION_STAGES:
            raise InputError(src, "fusion_stages", f"must be one of {FUSION_STAGES}, got {self.fusion_stages!r}")
        if not isinstance(self.unet_base_channels, int) or self.unet_base_channels < 1:
            raise InputError(src, "unet_base_channels", f"must be a positive integer, got {self.unet_base_channels}")
        if self.fusion and not self.distance_branch:
            raise InputError(src, "fusion", "θ-fusion needs the distance branch (distance_branch=True)")
        for name in ("distance_branch", "fusion", "rfp", "fusion_in_training"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(src, name, f"must be true or false, got {getattr(self, name)!r}")

    @classmethod
    def ramvsnet(cls, **overrides: Any) -> ModelConfig:
        """RA-MVSNet as in the paper: distance branch, θ-fusion (θ = 0.1), adaptive aggregation, plain FPN."""
        base = dict(distance_branch=True, fusion=True, aggregation="adaptive", rfp=False)
        return cls(**{**base, **overrides})

    @classmethod
    def casmvsnet(cls, **overrides: Any) -> ModelConfig:
        """The CasMVSNet baseline: probability branch only, plain expectation, variance aggregation."""
        base = dict(distance_branch=False, fusion=False, aggregation="variance", rfp=False)
        return cls(**{**base, **overrides})

    def to_json(self) -> str:
        """The config as a JSON object string (tuples become lists)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str, source: str = "ModelConfig") -> ModelConfig:
        """Rebuilds a config from :meth:`to_json` output; unknown or malformed fields raise InputError(source)."""
        data = parse_json_object(text, source)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(source, "config", f"unknown fields {unknown}")
        try:
            return cls(**data)
        except InputError as exc:
            raise InputError(source, f"config.{exc.field}", exc.message) from None
