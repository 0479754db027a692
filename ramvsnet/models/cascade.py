"""The three-stage cascade: CasMVSNet, and RA-MVSNet with its signed-distance branch and θ-fusion.

Per stage s (strides 4, 2, 1; ``config.num_hypotheses[s]`` planes):

1. features of every view at the stage's scale (one shared FPN or RFP; intrinsics ``scale_intrinsics_for_stride``);
2. hypotheses: stage 1 spans [depth_min, depth_max]; stages 2 and 3 centre their planes on the previous stage's
   final depth (detached, upsampled) with spacing ``interval_ratios[s] × base_interval``;
3. plane-sweep warp of each source view and aggregation into a cost volume (variance or adaptive);
4. the 3D U-Net trunk, the probability head and (with the distance branch) the distance head;
5. depth: θ-fusion of P and S when ``config.fusion`` and the model is in eval mode (or ``fusion_in_training``), at
   every stage (``fusion_stages="all"``, so the next stage is centred on the fused depth) or at the last stage
   only (``"last"``); otherwise the plain expectation. The plain expectation is always returned as
   ``depth_expectation``;
6. photometric confidence around the expected plane index of the weights the depth used.

Images are normalised inside the model with the ImageNet mean and standard deviation (inputs are RGB in [0, 1]),
so callers never normalise (``config.image_normalization = "none"``, set for imported cascade-stereo weights,
feeds them as given).

How a forward runs is not in this file: an :class:`~ramvsnet.models.execution.ExecutionPlan`, chosen once per
forward (:meth:`CascadeMVSNet.execution_plan`), supplies the autocast context, the image and feature layouts, the
cost volume of each stage and the U-Net's input layout. With autograd (training) it is the reference path: float32,
``grid_sample``, one whole-stage cost volume, contiguous layouts (bf16 Conv3d backward is unreliable on this
torch's CPU kernels). Without autograd it is the fast path: bf16 autocast per ``inference_precision``, OpenCV's
remap per ``warp_sampler``, the cost built a few planes at a time in channels-last-3d; see ``execution.py``.
Warping geometry, cost accumulation, softmax, tanh, fusion, depth and confidence are float32 on both paths.

Loops: over the 3 stages and over views (FPN per view, warp-and-accumulate per source view) — each bounds the peak
memory to one view's intermediates; the fast path also loops over plane chunks; no loop touches pixels.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import torch
from torch import Tensor, nn

from ramvsnet.data.batch import MVSBatch
from ramvsnet.errors import InputError
from ramvsnet.geometry.hypotheses import base_interval, refined_hypotheses, stage1_hypotheses
from ramvsnet.geometry.projection import scale_intrinsics_for_stride
from ramvsnet.geometry.warping import Sampler
from ramvsnet.models.confidence import expected_index, photometric_confidence
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.cost_volume import build_aggregation
from ramvsnet.models.execution import COST_CHUNK_ELEMENTS, ExecutionPlan, Precision, choose_plan
from ramvsnet.models.fpn import FeaturePyramid
from ramvsnet.models.fused_cost import SourceViews
from ramvsnet.models.fusion import fuse_planes, weighted_depth
from ramvsnet.models.heads import DistanceHead, DistanceNetwork, ProbabilityHead, probability_and_distance
from ramvsnet.models.outputs import MVSOutput, StageOutput
from ramvsnet.models.regularization import CostRegularization
from ramvsnet.models.rfp import RecursiveFeaturePyramid
from ramvsnet.models.tiling import RowTile, row_tiles, rows_within_budget, stage_bytes_per_row
from ramvsnet.runtime import large_blocks_mapped

# COST_CHUNK_ELEMENTS and Precision are execution.py's, re-exported; execution_plan reads this module's
# COST_CHUNK_ELEMENTS at every forward, so setting ``cascade.COST_CHUNK_ELEMENTS`` changes the fast path's chunks.
__all__ = ["COST_CHUNK_ELEMENTS", "SIZE_MULTIPLE", "STAGE_STRIDES", "CascadeMVSNet", "Precision", "ViewFeatures"]

#: One view's features at the three stage scales as the warp samples them (``ExecutionPlan.prepare_features``):
#: (B, C_s, H / stride_s, W / stride_s) for the strides 4, 2, 1 (:meth:`CascadeMVSNet.view_features`).
ViewFeatures = tuple[Tensor, Tensor, Tensor]

#: Total stride of each stage's feature map relative to the input image.
STAGE_STRIDES = (4, 2, 1)
#: Input height and width must be multiples of this (1/4 features through three stride-2 U-Net levels).
SIZE_MULTIPLE = 32

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class CascadeMVSNet(nn.Module):
    """Three-stage cascade MVS network (CasMVSNet, or RA-MVSNet with the distance branch).

    Args:
        config: the architecture (``ModelConfig.ramvsnet()`` or ``ModelConfig.casmvsnet()``, or any ablation).

    Attributes:
        inference_precision: ``"auto"`` (bf16 autocast on CPUs with native bf16, else float32), ``"bf16"`` or
            ``"fp32"``; only used in eval mode without autograd (the fast path of ``execution.py``).
        warp_sampler: ``"auto"`` (the fused native cost kernel for CPU inference where it was built, else OpenCV's
            remap, 2–4× faster than grid_sample, bilinear weights quantised to 1/32 pixel; grid_sample under
            ``config.warp_convention = "cascade-stereo"``),
            ``"torch"`` (grid_sample, exact) or ``"opencv"``; only used without autograd (training always samples
            with grid_sample).
        stage_memory_mb: None (default), or the MiB one stage's cost volume, U-Net and heads may take at once:
            a stage whose estimated working set exceeds it runs in row tiles with halos (``tiling.py``), with the
            same result, at the price of computing the halo rows twice; inference without autograd only.
    """

    def __init__(self, config: ModelConfig | None = None) -> None:
        super().__init__()
        self.config = config if config is not None else ModelConfig.ramvsnet()
        cfg = self.config
        channels = cfg.feature_channels
        self.features = RecursiveFeaturePyramid(channels) if cfg.rfp else FeaturePyramid(channels)
        self.aggregations = nn.ModuleList([build_aggregation(kind, c, cfg.adaptive_normalization)
                                           for kind, c in zip(cfg.stage_aggregations, channels)])
        self.regularizations = nn.ModuleList([CostRegularization(c, cfg.unet_base_channels) for c in channels])
        trunk = cfg.unet_base_channels
        self.prob_heads = nn.ModuleList([ProbabilityHead(trunk) for _ in channels])
        self.distance_heads: nn.ModuleList | None = None
        self.distance_networks: nn.ModuleList | None = None
        if cfg.distance_branch and cfg.distance_network == "head":
            self.distance_heads = nn.ModuleList([DistanceHead(trunk) for _ in channels])
        elif cfg.distance_branch:
            self.distance_networks = nn.ModuleList([DistanceNetwork(c, cfg.unet_base_channels) for c in channels])
        self.register_buffer("image_mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("image_std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.inference_precision: Precision = "auto"
        self.warp_sampler: Sampler = "auto"
        self.stage_memory_mb: float | None = None

    # ------------------------------------------------------------------ inputs
    @staticmethod
    def _validate(images: Tensor, intrinsics: Tensor, extrinsics: Tensor, depth_min: Tensor,
                  depth_max: Tensor) -> None:
        src = "CascadeMVSNet.forward"
        if images.dim() != 5 or images.shape[2] != 3:
            raise InputError(src, "images", f"must be (B, V, 3, H, W), got {tuple(images.shape)}")
        b, v, _, h, w = images.shape
        if v < 2:
            raise InputError(src, "images", f"needs a reference and at least one source view (V ≥ 2), got V = {v}")
        if h % SIZE_MULTIPLE or w % SIZE_MULTIPLE or h == 0 or w == 0:
            raise InputError(src, "images", f"height and width must be positive multiples of {SIZE_MULTIPLE}, "
                             f"got {h}×{w} (pad or crop the images)")
        if tuple(intrinsics.shape) != (b, v, 3, 3):
            raise InputError(src, "intrinsics", f"must be {(b, v, 3, 3)}, got {tuple(intrinsics.shape)}")
        if tuple(extrinsics.shape) != (b, v, 4, 4):
            raise InputError(src, "extrinsics", f"must be {(b, v, 4, 4)}, got {tuple(extrinsics.shape)}")
        for name, t in (("depth_min", depth_min), ("depth_max", depth_max)):
            if tuple(t.shape) != (b,):
                raise InputError(src, name, f"must be ({b},), got {tuple(t.shape)}")
            if not bool(torch.isfinite(t).all()):
                raise InputError(src, name, "must be finite")
        if not bool((depth_min > 0).all()):
            raise InputError(src, "depth_min", "must be positive")
        if not bool((depth_max > depth_min).all()):
            raise InputError(src, "depth_max", "must be greater than depth_min")

    def _validate_features(self, images: Tensor, features: Sequence[ViewFeatures]) -> None:
        b, v, _, h, w = images.shape
        if len(features) != v:
            raise InputError("CascadeMVSNet.forward", "features", f"must hold {v} views, got {len(features)}")
        for view in features:
            shapes = [tuple(f.shape) for f in view]
            expected = [(b, c, h // stride, w // stride)
                        for c, stride in zip(self.config.feature_channels, STAGE_STRIDES)]
            if shapes != expected:
                raise InputError("CascadeMVSNet.forward", "features", f"must be {expected} per view, got {shapes}")

    def execution_plan(self, device: torch.device | str) -> ExecutionPlan:
        """The plan a forward on ``device`` would use now (autograd state, mode, ``inference_precision``,
        ``warp_sampler``, ``config.warp_convention``); see ``execution.py``."""
        return choose_plan(device, training=self.training, precision=self.inference_precision,
                           sampler=self.warp_sampler, convention=self.config.warp_convention,
                           chunk_elements=COST_CHUNK_ELEMENTS)

    def _use_bf16(self, device: torch.device) -> bool:
        """Whether a forward on ``device`` would run its convolutions in bf16 (``execution_plan(device).bf16``)."""
        return self.execution_plan(device).bf16

    def _fuses(self, stage_index: int) -> bool:
        """Whether stage ``stage_index`` (0-based) θ-fuses its depth in the current mode."""
        if not self.config.fusion or (self.training and not self.config.fusion_in_training):
            return False
        return self.config.fusion_stages == "all" or stage_index == len(self.config.num_hypotheses) - 1

    # ------------------------------------------------------------------ forward
    def view_features(self, image: Tensor, plan: ExecutionPlan | None = None) -> ViewFeatures:
        """One view's features at the three stage scales, exactly as :meth:`forward` computes them.

        A caller that predicts many references of one scene computes each view's features once and passes them
        to :meth:`forward` (``features=``) for every reference it takes part in (``infer`` does).

        Args:
            image: (B, 3, H, W) RGB in [0, 1]; H and W multiples of 32.
            plan: the plan of the forwards that will use them (default :meth:`execution_plan`).

        On the CPU without autograd the pass runs under :func:`ramvsnet.runtime.large_blocks_mapped`: its kept maps
        and freed temporaries would otherwise fragment the tuned heap that the stages' volumes then grow
        (512×640, N = 5: the forward's peak RSS about 440 → 370 MB, the time unchanged).
        """
        plan = self.execution_plan(image.device) if plan is None else plan
        mapped = image.device.type == "cpu" and not torch.is_grad_enabled()
        with large_blocks_mapped() if mapped else contextlib.nullcontext(), plan.autocast():
            image = image.to(torch.float32)
            if self.config.image_normalization == "imagenet":
                image = (image - self.image_mean) / self.image_std
            coarse, middle, fine = (plan.prepare_features(feat) for feat in self.features(plan.prepare_image(image)))
        return coarse, middle, fine

    def forward(self, images: Tensor, intrinsics: Tensor, extrinsics: Tensor, depth_min: Tensor,
                depth_max: Tensor, *, theta: float | None = None, plan: ExecutionPlan | None = None,
                features: Sequence[ViewFeatures] | None = None) -> MVSOutput:
        """Depth of the reference view (view 0) at three scales.

        Args:
            images: (B, V, 3, H, W) RGB in [0, 1]; view 0 is the reference. V ≥ 2; H and W multiples of 32.
            intrinsics: (B, V, 3, 3) pixel intrinsics of the images as given.
            extrinsics: (B, V, 4, 4) world→camera, scene units.
            depth_min, depth_max: (B,) reference depth range, scene units.
            theta: fusion threshold overriding ``config.theta`` (only used when the model fuses).
            plan: how to run this forward (default :meth:`execution_plan`); e.g.
                ``ExecutionPlan.reference(device)`` runs the reference path at inference. The fast path is for
                passes without autograd.
            features: the V views' :meth:`view_features`, computed with the same plan, instead of computing
                them from ``images`` (which then only give the shapes).

        Returns:
            :class:`MVSOutput` with three :class:`StageOutput` (1/4, 1/2, full resolution).
        """
        self._validate(images, intrinsics, extrinsics, depth_min, depth_max)
        theta = self.config.theta if theta is None else float(theta)
        if not 0.0 < theta <= 1.0:
            raise InputError("CascadeMVSNet.forward", "theta", f"must lie in (0, 1], got {theta}")
        device = images.device
        intrinsics = intrinsics.to(torch.float32)
        extrinsics = extrinsics.to(torch.float32)
        depth_min = depth_min.to(torch.float32)
        depth_max = depth_max.to(torch.float32)
        plan = self.execution_plan(device) if plan is None else plan

        num_views = images.shape[1]
        if features is not None:
            self._validate_features(images, features)
        else:  # a loop over views keeps the FPN's full-resolution intermediates to one view
            features = [self.view_features(images[:, v], plan) for v in range(num_views)]
        del images
        stage_features: list[list[Tensor]] = [[view[s] for view in features] for s in range(len(STAGE_STRIDES))]
        del features

        cfg = self.config
        base = base_interval(depth_min, depth_max, cfg.num_hypotheses[0], cfg.interval_ratios[0])
        if cfg.base_interval_divisor is not None:  # alibaba/cascade-stereo's base interval (imported weights)
            base = (depth_max - depth_min) / cfg.base_interval_divisor
        stages: list[StageOutput] = []
        prev_depth: Tensor | None = None
        for s, stride in enumerate(STAGE_STRIDES):
            feats = stage_features[s]
            stage_features[s] = []  # drop the list's references once this stage is done
            h, w = feats[0].shape[-2:]
            k_stage = scale_intrinsics_for_stride(intrinsics, stride)
            num = cfg.num_hypotheses[s]
            interval = cfg.interval_ratios[s] * base
            if prev_depth is None:
                hypotheses = stage1_hypotheses(depth_min, depth_max, num, h, w)
            else:
                hypotheses = refined_hypotheses(prev_depth, num, interval, depth_min, depth_max, h, w,
                                                window=cfg.hypothesis_window, upsampling=cfg.depth_upsampling)
            spacing = interval  # of the planes as built; the cascade-stereo fields space them otherwise
            if prev_depth is None and cfg.base_interval_divisor is not None:
                spacing = (depth_max - depth_min) / (num - 1)
            elif prev_depth is not None and cfg.hypothesis_window == "cascade-stereo":
                spacing = interval * (num / (num - 1))
            tiles = self._row_tiles(plan, feats[0].shape[0], feats[0].shape[1], num, h, w)
            with plan.autocast():
                if len(tiles) == 1:
                    warp_sources = SourceViews(feats, k_stage, extrinsics, convention=cfg.warp_convention)
                    costs = [plan.prepare_for_unet(plan.build_cost(self.aggregations[s], feats[0], warp_sources,
                                                                   hypotheses))]
                    del feats, warp_sources
                    prob, distance = self._volumes(s, costs)
                else:
                    prob, distance = self._tiled_volumes(s, plan, tiles, feats, k_stage, extrinsics, hypotheses)
                    del feats
                stage = self._predict(s, prob, distance, hypotheses, spacing, theta)
                del prob, distance
            stages.append(stage)
            prev_depth = stage.depth.detach()  # only the last stage may drop pixels, so every centre has a depth
        return MVSOutput(stages=tuple(stages))

    def forward_batch(self, batch: MVSBatch, *, theta: float | None = None) -> MVSOutput:
        """:meth:`forward` on an :class:`MVSBatch` (its ground truth is ignored)."""
        return self.forward(batch.images, batch.intrinsics, batch.extrinsics, batch.depth_min, batch.depth_max,
                            theta=theta)

    # ------------------------------------------------------------------ stage parts
    def _row_tiles(self, plan: ExecutionPlan, batch: int, channels: int, planes: int, height: int,
                   width: int) -> list[RowTile]:
        """The row tiles of a stage (``tiling.py``): one whole tile unless ``stage_memory_mb`` is set and the
        stage's estimated working set exceeds it, at inference without autograd. The separate distance network
        (``config.distance_network = "separate"``) is never tiled (its receptive field is not covered by
        :data:`~ramvsnet.models.tiling.HALO_ROWS`)."""
        if (self.stage_memory_mb is None or self.training or torch.is_grad_enabled()
                or self.distance_networks is not None):
            return row_tiles(height, None)
        per_row = stage_bytes_per_row(batch, channels, planes, width, self.config.unet_base_channels,
                                      2 if plan.bf16 else 4)
        return row_tiles(height, rows_within_budget(self.stage_memory_mb, per_row))

    def _tiled_volumes(self, s: int, plan: ExecutionPlan, tiles: list[RowTile], feats: list[Tensor],
                       intrinsics: Tensor, extrinsics: Tensor, hypotheses: Tensor) -> tuple[Tensor, Tensor | None]:
        """:meth:`_volumes` of stage ``s`` a band of rows at a time (``tiling.py``): per tile, the reference
        features and planes cut to the tile's rows (``SourceViews.row_offset``), the source views whole.

        Args:
            feats: the stage's V feature maps (B, C, H, W), index 0 the reference.
            intrinsics: (B, V, 3, 3) of the stage's feature maps; extrinsics (B, V, 4, 4).
            hypotheses: (B, D, H, W) plane depths.

        Returns:
            (prob, distance): (B, D, H, W) each (distance None without the distance branch), the rows of every
            tile's kept band.
        """
        prob = distance = None
        for tile in tiles:
            rows = slice(tile.in_start, tile.in_stop)
            tile_feats = [feats[0][:, :, rows]] + feats[1:]
            sources = SourceViews(tile_feats, intrinsics, extrinsics, convention=self.config.warp_convention,
                                  row_offset=tile.in_start)
            costs = [plan.prepare_for_unet(plan.build_cost(self.aggregations[s], tile_feats[0], sources,
                                                           hypotheses[:, :, rows]))]
            del tile_feats, sources
            tile_prob, tile_distance = self._volumes(s, costs)
            if prob is None:
                b, d, _, w = tile_prob.shape
                prob = tile_prob.new_empty((b, d, hypotheses.shape[2], w))
                if tile_distance is not None:
                    distance = tile_distance.new_empty((b, d, hypotheses.shape[2], w))
            prob[:, :, tile.out_start:tile.out_stop] = tile_prob[:, :, tile.keep]
            if distance is not None:
                distance[:, :, tile.out_start:tile.out_stop] = tile_distance[:, :, tile.keep]
            del tile_prob, tile_distance
        assert prob is not None  # at least one tile
        return prob, distance

    def _volumes(self, s: int, costs: list[Tensor]) -> tuple[Tensor, Tensor | None]:
        """The U-Net and the heads of stage ``s`` on its cost (B, C, D, H, W): (prob, distance), (B, D, H, W)
        each, distance None without the distance branch.

        ``costs`` holds the cost and is emptied, so that the cost is freed as soon as the U-Net's first conv has
        read it (the largest volume of a forward: 168 MB in float32 at stage 2 for 512×640), which no callee can
        do while a caller's name holds it.
        """
        distance = None
        if self.distance_networks is not None:
            cost = costs.pop()
            trunk = self.regularizations[s](cost)
            distance = self.distance_networks[s](cost)
            del cost
        else:
            trunk = self.regularizations[s].consume(costs)
        if self.distance_heads is not None:
            prob, distance = probability_and_distance(self.prob_heads[s], self.distance_heads[s], trunk)
        else:
            prob = self.prob_heads[s](trunk)
        del trunk
        return prob, distance

    def _predict(self, s: int, prob: Tensor, distance: Tensor | None, hypotheses: Tensor, interval: Tensor,
                 theta: float) -> StageOutput:
        """Depth, confidence and θ-fusion of stage ``s`` from its volumes (B, D, H, W) at ``hypotheses``."""
        cfg = self.config
        kept_mass = dropped = None
        with torch.autocast(device_type=prob.device.type, enabled=False):
            hyp = hypotheses.to(torch.float32)
            plain_weights = prob / prob.sum(dim=1, keepdim=True)
            depth_expectation = weighted_depth(plain_weights, hyp)
            if self._fuses(s) and distance is not None:
                # Dropping (Algorithm 1) leaves a pixel without depth, which only the last stage may do: an
                # earlier stage must give the next one a centre, so it falls back to all planes there.
                last = s == len(cfg.num_hypotheses) - 1
                fallback = cfg.fusion_fallback if last else "all"
                fused = fuse_planes(prob, distance, theta, fallback, cfg.fusion_min_kept_mass)
                weights, kept_mass, dropped = fused.weights, fused.kept_mass, fused.dropped
                depth = weighted_depth(weights, hyp)
            else:
                weights, depth = plain_weights, depth_expectation
                if distance is not None:
                    kept_mass = torch.ones_like(depth_expectation)
            confidence = photometric_confidence(prob, expected_index(weights))
            if dropped is not None:
                confidence = torch.where(dropped, torch.zeros_like(confidence), confidence)
        return StageOutput(depth=depth, depth_expectation=depth_expectation, confidence=confidence,
                           prob_volume=prob, distance_volume=distance, hypotheses=hypotheses, interval=interval,
                           stage=s + 1, kept_mass=kept_mass, dropped=dropped)
