"""Configuration of the cascade network: one frozen dataclass, one field per ablation switch.

The paper's ablation table (Region-Aware MVSNet, CVPR 2023) maps onto single fields:

=====================================  ===============================================================
row                                    config
=====================================  ===============================================================
Baseline (CasMVSNet)                   ``ModelConfig.casmvsnet()``: no distance branch, no fusion, variance
Two-branch, without fusion             ``replace(ModelConfig.ramvsnet(), fusion=False)``
Two-branch, with fusion                ``ModelConfig.ramvsnet()``
Two-branch, with fusion, + RFP         ``replace(ModelConfig.ramvsnet(), rfp=True)``
variance vs adaptive aggregation       ``aggregation="variance"`` / ``"adaptive"`` (or one per stage)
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
AdaptiveNormalization = Literal["views", "weights", "weights_floor"]
ADAPTIVE_NORMALIZATIONS = ("views", "weights", "weights_floor")
FusionStages = Literal["all", "last"]
FUSION_STAGES = ("all", "last")
FusionFallback = Literal["all", "drop"]
FUSION_FALLBACKS = ("all", "drop")
DistanceNetwork = Literal["head", "separate"]
DISTANCE_NETWORKS = ("head", "separate")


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
        fusion_stages: where θ-fusion replaces the expectation: only the ``"last"`` stage (default; earlier stages
            use the plain expectation, so θ changes only the final depth; the paper's Algorithm 1 speaks of "the
            final depth") or ``"all"`` stages (each later stage is centred on the fused depth). The default is
            measured: training centres stages 2–3 on the plain expectation, and fusing earlier stages at test time
            then costs 2.2× the validation AbsRel at θ = 0.1 (0.0177 vs 0.0081, bench/RESULTS.md).
        rfp: use the Recursive Feature Pyramid (DetectoRS) feature extractor instead of the plain FPN.
        aggregation: ``"variance"`` (CasMVSNet) or ``"adaptive"`` (the paper's eq. 3, learned pixel-wise weights)
            for every stage, or a sequence of three, one per stage coarse to fine (an ablation, e.g.
            ``("adaptive", "adaptive", "variance")``).
        adaptive_normalization: what the adaptive cost's sum over views is divided by: ``"views"`` (eq. 3: the
            number of valid source views, N − 1 where all are valid), ``"weights"`` (their summed weights Σ Wᵢ,
            a weighted mean) or ``"weights_floor"`` (Σ Wᵢ, but never less than half the valid views); the last two
            are not in the paper, ablations: see ``cost_volume.py``.
        unet_base_channels: channels of the first level of the 3D U-Net (CasMVSNet: 8, then 16, 32, 64).
        fusion_in_training: also fuse in training mode (default False, see the module docstring).
        fusion_fallback: what θ-fusion does at a pixel whose kept planes hold at most ``fusion_min_kept_mass`` of
            the probability: ``"all"`` falls back to the plain expectation over all planes; ``"drop"`` is the
            paper's Algorithm 1 read literally (D starts at 0 and only kept planes add to it): the pixel gets no
            depth (0) and zero confidence. Dropping applies to the final (last) stage; an earlier fused stage
            falls back to all planes there, so the next stage still has a centre.
        fusion_min_kept_mass: ε of the guarded rule: the fallback applies where the kept probability mass is
            ≤ ε (0 = only where no plane is kept or the kept planes' probabilities underflow to 0).
        distance_network: ``"head"`` (one 3×3×3 conv and tanh on the shared U-Net trunk) or ``"separate"`` (a
            light 3D CNN of its own on the cost volume, the paper's "tanh-based 3D CNN"; see
            :class:`ramvsnet.models.heads.DistanceNetwork`).
        sdf_scale_planes: τ of the distance target in hypothesis spacings of the stage: S* = tanh(dist / τ_s),
            τ_s = sdf_scale_planes × the stage's plane spacing. It fixes what S means, so training, meshing and
            the θ ranges all read it from here (θ = 0.1 ↔ about one spacing at τ = 10).

    Reference-compatibility fields (``ramvsnet import cascade-stereo`` sets them; the defaults are this project's
    behaviour; docs/ARCHITECTURE.md, "Importing cascade-stereo checkpoints", gives each one's measured effect):
        image_normalization: ``"imagenet"`` (subtract the ImageNet mean, divide by its std inside the model) or
            ``"none"`` (the network sees RGB in [0, 1] as given, as alibaba/cascade-stereo's loaders feed it).
        warp_convention: ``"aligned"`` (``grid_sample(align_corners=True)``, x = 2u/(W−1) − 1, invalid warps
            masked and left out of the variance) or ``"cascade-stereo"`` (the same normalisation under
            ``align_corners=False``, i.e. sampling at u·W/(W−1) − 0.5; no mask: zero padding outside the source,
            points behind it sampled where the division puts them, every view counted in the variance).
        depth_upsampling: how a refinement stage reads the previous depth: ``"stride"`` (fine pixel x at coarse
            x / s) or ``"half-pixel"`` (``F.interpolate(bilinear, align_corners=False)``: (x + 0.5)/s − 0.5).
        hypothesis_window: ``"clamped"`` (D planes spaced Δ = ratio × base, centred on the previous depth and
            shifted into [depth_min, depth_max]) or ``"cascade-stereo"`` (D planes from c − D/2·Δ to c + D/2·Δ,
            spacing D·Δ/(D − 1), not confined to the range).
        base_interval_divisor: None (base = (depth_max − depth_min) / ((N₁ − 1) · ratio₁)) or n: base =
            (depth_max − depth_min) / n (cascade-stereo: the number of depth values its loader makes, 192 on DTU).
    """

    num_hypotheses: tuple[int, ...] = (64, 32, 8)
    interval_ratios: tuple[float, ...] = (4.0, 2.0, 1.0)
    feature_channels: tuple[int, ...] = (32, 16, 8)
    distance_branch: bool = True
    fusion: bool = True
    theta: float = 0.1
    fusion_stages: FusionStages = "last"
    rfp: bool = False
    aggregation: Aggregation | tuple[Aggregation, ...] = "adaptive"
    adaptive_normalization: AdaptiveNormalization = "views"
    unet_base_channels: int = 8
    fusion_in_training: bool = False
    fusion_fallback: FusionFallback = "all"
    fusion_min_kept_mass: float = 0.0
    distance_network: DistanceNetwork = "head"
    sdf_scale_planes: float = 10.0
    # Reference-compatibility fields (alibaba/cascade-stereo import)
    image_normalization: Literal["imagenet", "none"] = "imagenet"
    warp_convention: Literal["aligned", "cascade-stereo"] = "aligned"
    depth_upsampling: Literal["stride", "half-pixel"] = "stride"
    hypothesis_window: Literal["clamped", "cascade-stereo"] = "clamped"
    base_interval_divisor: float | None = None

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
        if isinstance(self.aggregation, (tuple, list)):
            object.__setattr__(self, "aggregation", tuple(self.aggregation))
            if len(self.aggregation) != 3 or any(a not in _AGGREGATIONS for a in self.aggregation):
                raise InputError(src, "aggregation",
                                 f"needs one of {_AGGREGATIONS} or three of them (one per stage), "
                                 f"got {list(self.aggregation)}")
        elif self.aggregation not in _AGGREGATIONS:
            raise InputError(src, "aggregation", f"must be one of {_AGGREGATIONS}, got {self.aggregation!r}")
        if self.adaptive_normalization not in ADAPTIVE_NORMALIZATIONS:
            raise InputError(src, "adaptive_normalization",
                             f"must be one of {ADAPTIVE_NORMALIZATIONS}, got {self.adaptive_normalization!r}")
        if self.fusion_stages not in FUSION_STAGES:
            raise InputError(src, "fusion_stages", f"must be one of {FUSION_STAGES}, got {self.fusion_stages!r}")
        if self.fusion_fallback not in FUSION_FALLBACKS:
            raise InputError(src, "fusion_fallback",
                             f"must be one of {FUSION_FALLBACKS}, got {self.fusion_fallback!r}")
        if self.distance_network not in DISTANCE_NETWORKS:
            raise InputError(src, "distance_network",
                             f"must be one of {DISTANCE_NETWORKS}, got {self.distance_network!r}")
        for name, low, high in (("fusion_min_kept_mass", 0.0, 1.0), ("sdf_scale_planes", 1e-3, 1e4)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= float(value) < high:
                raise InputError(src, name, f"must be a number in [{low}, {high}), got {value!r}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.unet_base_channels, int) or self.unet_base_channels < 1:
            raise InputError(src, "unet_base_channels", f"must be a positive integer, got {self.unet_base_channels}")
        if self.fusion and not self.distance_branch:
            raise InputError(src, "fusion", "θ-fusion needs the distance branch (distance_branch=True)")
        for name in ("distance_branch", "fusion", "rfp", "fusion_in_training"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(src, name, f"must be true or false, got {getattr(self, name)!r}")
        # Reference-compatibility fields (alibaba/cascade-stereo import)
        for name, choices in (("image_normalization", ("imagenet", "none")),
                              ("warp_convention", ("aligned", "cascade-stereo")),
                              ("depth_upsampling", ("stride", "half-pixel")),
                              ("hypothesis_window", ("clamped", "cascade-stereo"))):
            if getattr(self, name) not in choices:
                raise InputError(src, name, f"must be one of {choices}, got {getattr(self, name)!r}")
        divisor = self.base_interval_divisor
        if divisor is not None:
            if (isinstance(divisor, bool) or not isinstance(divisor, (int, float))
                    or not 0.0 < float(divisor) < float("inf")):
                raise InputError(src, "base_interval_divisor",
                                 f"must be null or a positive finite number, got {divisor!r}")
            object.__setattr__(self, "base_interval_divisor", float(divisor))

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

    @property
    def stage_aggregations(self) -> tuple[Aggregation, Aggregation, Aggregation]:
        """The aggregation of each stage, coarse to fine."""
        if isinstance(self.aggregation, tuple):
            return self.aggregation  # type: ignore[return-value]
        return (self.aggregation,) * 3  # type: ignore[return-value]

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
