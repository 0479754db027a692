"""The network as a library call: ``ramvsnet.load(name_or_path) -> Predictor``, ``Predictor.predict(...)``.

``predict`` takes one reference view and its sources as arrays (numpy or torch), any image size (padded inside to
the network's multiple of 32 by edge replication, which leaves the intrinsics unchanged, and cropped back), and
returns the reference view's depth, confidence, kept probability mass and per-stage volumes as numpy arrays::

    import ramvsnet
    predictor = ramvsnet.load("ramvsnet")                        # bundled weights, or a .safetensors path
    prediction = predictor.predict(images, intrinsics, extrinsics, (425.0, 935.0))
    prediction.depth                                             # (H, W) float32, scene units

The plane counts follow :func:`ramvsnet.inference.planes.default_planes` (the trained epipolar step, measured
between view 0 and view 1) unless
``planes`` is given; θ and the fusion rule are the weights' own unless overridden per call.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ramvsnet.data.transforms import ViewArrays, enlarge_view
from ramvsnet.errors import InputError
from ramvsnet.geometry.stage_grid import stage_stride, to_stage_grid
from ramvsnet.inference.config import checked_upscale, checked_upscale_at
from ramvsnet.inference.edge_merge import RunMaps, depth_edges, merge_at_edges, merge_volumes_at_edges
from ramvsnet.inference.planes import default_planes, epipolar_length_px, parse_planes
from ramvsnet.inference.run_folder import StageVolumes
from ramvsnet.inference.runner import final_maps, on_run_grid, pad_images, stage_volumes
from ramvsnet.models.cascade import STAGE_STRIDES, CascadeMVSNet
from ramvsnet.models.tiling import checked_budget

__all__ = ["Prediction", "Predictor", "StagePrediction", "load"]


@dataclass(frozen=True)
class StagePrediction:
    """One cascade stage of the reference view, cropped to the image grid (ceil(H / stride) × ceil(W / stride)).

    Attributes:
        prob: (D, H_s, W_s) float32 softmax probabilities over the hypotheses.
        hypotheses: (D, H_s, W_s) float32 hypothesis depths, scene units.
        distance: (D, H_s, W_s) float32 predicted signed distance (tanh range), or None (casmvsnet).
        depth: (H_s, W_s) float32 the stage's depth, scene units.
    """

    prob: np.ndarray
    hypotheses: np.ndarray
    distance: np.ndarray | None
    depth: np.ndarray


@dataclass(frozen=True)
class Prediction:
    """The reference view's result.

    Attributes:
        depth: (H, W) float32 final depth, scene units (0 where θ-fusion dropped the pixel).
        confidence: (H, W) float32 photometric confidence in [0, 1].
        kept_mass: (H, W) float32 probability mass of the planes θ-fusion kept, or None without a distance branch.
        stages: the three stages, coarse to fine.
        theta: the θ applied.
        planes: hypotheses per stage.
    """

    depth: np.ndarray
    confidence: np.ndarray
    kept_mass: np.ndarray | None
    stages: tuple[StagePrediction, ...]
    theta: float
    planes: tuple[int, ...]


def _as_tensor(value: Any, name: str, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        tensor = value.detach().cpu()
    else:
        try:
            tensor = torch.from_numpy(np.ascontiguousarray(value))
        except (TypeError, ValueError):
            raise InputError("Predictor.predict", name, f"must be a numpy array or a torch tensor, got "
                                                      f"{type(value).__name__}") from None
    if tensor.dtype == torch.uint8 and dtype.is_floating_point:
        return tensor.to(dtype) / 255.0
    return tensor.to(dtype)


def _images(images: Any) -> torch.Tensor:
    """(V, H, W, 3) or (V, 3, H, W), uint8 or float in [0, 1] → (V, 3, H, W) float32."""
    tensor = _as_tensor(images, "images")
    if tensor.dim() != 4 or 3 not in (tensor.shape[1], tensor.shape[-1]):
        raise InputError("Predictor.predict", "images", f"must be (V, H, W, 3) or (V, 3, H, W), got "
                                                        f"{tuple(tensor.shape)}")
    if tensor.shape[1] != 3:
        tensor = tensor.permute(0, 3, 1, 2)
    if not bool(torch.isfinite(tensor).all()):
        raise InputError("Predictor.predict", "images", "must be finite")
    return tensor.contiguous()


def _enlarged(images: torch.Tensor, intrinsics: torch.Tensor, factor: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(V, 3, H, W) images in [0, 1] and (V, 3, 3) K enlarged ``factor`` times as ``infer --upscale`` enlarges
    them (:func:`ramvsnet.data.transforms.enlarge_view`)."""
    views = [enlarge_view(ViewArrays(image=image.permute(1, 2, 0).numpy(), intrinsic=k.double().numpy()), factor)
             for image, k in zip(images, intrinsics)]
    enlarged = torch.from_numpy(np.stack([view.image for view in views])).permute(0, 3, 1, 2).clamp(0.0, 1.0)
    return enlarged.contiguous(), torch.from_numpy(np.stack([view.intrinsic for view in views])).float()


def _merged(plain: tuple[RunMaps, tuple[StagePrediction, ...]], enlarged: tuple[RunMaps, tuple[StagePrediction, ...]]
            ) -> tuple[RunMaps, tuple[StagePrediction, ...]]:
    """``upscale_at="edges"``: the enlarged forward's maps and later stages near the plain depth's edges, as
    ``infer`` merges them (:mod:`ramvsnet.inference.edge_merge`)."""
    edges = depth_edges(plain[0].depth)
    as_volumes = [[StageVolumes(prob=stage.prob, sdf=stage.distance, hypotheses=stage.hypotheses) for stage in
                   result[1]] for result in (plain, enlarged)]
    volumes = merge_volumes_at_edges(*as_volumes, edges)
    stages = [plain[1][0]]
    for low, high, merged in zip(plain[1][1:], enlarged[1][1:], volumes[1:]):
        mask = to_stage_grid(edges, stage_stride(edges.shape, low.depth.shape))
        stages.append(StagePrediction(prob=merged.prob, hypotheses=merged.hypotheses, distance=merged.sdf,
                                      depth=np.where(mask, high.depth, low.depth)))
    return merge_at_edges(plain[0], enlarged[0], edges), tuple(stages)


class Predictor:
    """A loaded network, ready to predict (eval mode, its device, bf16 convolutions where the CPU has them).

    Args:
        model: the network.
        weights: the file it came from (for provenance), or None.
        card: its card (the trained relative spacing sets the default plane counts).
    """

    def __init__(self, model: CascadeMVSNet, weights: Path | None = None, card: dict | None = None) -> None:
        self.model = model.eval()
        self.weights = weights
        self.card = card or {}
        self._trained = model.config

    @property
    def config(self):
        """The weights' :class:`ramvsnet.models.config.ModelConfig` (as trained, θ-selected)."""
        return self._trained

    def predict(self, images: Any, intrinsics: Any, extrinsics: Any, depth_range: tuple[float, float], *,
                theta: float | None = None, planes: tuple[int, int, int] | str | None = None,
                precision: str = "auto", stage_memory_mb: float | None = None, upscale: int = 1,
                upscale_at: str = "all") -> Prediction:
        """Depth of view 0 from V ≥ 2 views.

        Args:
            images: (V, H, W, 3) or (V, 3, H, W), uint8 or float in [0, 1]; view 0 is the reference.
            intrinsics: (V, 3, 3) pixel intrinsics (pixel centres at integer coordinates).
            extrinsics: (V, 4, 4) world→camera, scene units.
            depth_range: (depth_min, depth_max) of the reference view, scene units.
            theta: θ override in (0, 1]; None = the weights'.
            planes: (N1, N2, N3) or "N1,N2,N3"; None = the default for this depth range (at ``upscale`` times the
                images' size).
            precision: "auto", "bf16" or "fp32".
            stage_memory_mb: None, or the MiB one stage's cost, U-Net and heads may take at once: larger stages run
                in row tiles with halos, the same depth in less memory, slower (``ramvsnet/models/tiling.py``).
            upscale: run the network on the images enlarged this many times (1–4, ``infer --upscale``) and return
                every output at the given images' pixels (the network's every ``upscale``-th pixel).
            upscale_at: "all", or "edges" (``infer --upscale-at edges``): a plain and an enlarged forward, the
                enlarged one's depth, confidence, kept mass and stages 2–3 near the plain depth's edges
                (:mod:`ramvsnet.inference.edge_merge`); stage 1 and ``planes`` are then the plain forward's.
        """
        imgs = _images(images)
        v, _, height, width = imgs.shape
        factor = checked_upscale(upscale, "Predictor.predict", "upscale")
        region = checked_upscale_at(upscale_at, "Predictor.predict", "upscale_at")
        if region == "edges" and factor == 1:
            raise InputError("Predictor.predict", "upscale_at", "'edges' needs upscale 2 or more")
        k = _as_tensor(intrinsics, "intrinsics")
        e = _as_tensor(extrinsics, "extrinsics")
        if tuple(k.shape) != (v, 3, 3):
            raise InputError("Predictor.predict", "intrinsics", f"must be ({v}, 3, 3), got {tuple(k.shape)}")
        if tuple(e.shape) != (v, 4, 4):
            raise InputError("Predictor.predict", "extrinsics", f"must be ({v}, 4, 4), got {tuple(e.shape)}")
        if not (bool(torch.isfinite(k).all()) and bool(torch.isfinite(e).all())):
            raise InputError("Predictor.predict", "intrinsics", "cameras must be finite")
        try:
            lo, hi = (float(x) for x in depth_range)
        except (TypeError, ValueError):
            raise InputError("Predictor.predict", "depth_range", f"must be (min, max), got {depth_range!r}") from None
        if isinstance(planes, str):
            planes = parse_planes(planes, "planes")
        elif planes is not None:
            planes = parse_planes(",".join(str(int(p)) for p in planes), "planes")
        if precision not in ("auto", "bf16", "fp32"):
            raise InputError("Predictor.predict", "precision", f"must be auto, bf16 or fp32, got {precision!r}")
        budget = checked_budget(stage_memory_mb, "Predictor.predict", "stage_memory_mb")
        applied = self._trained.theta if theta is None else float(theta)
        self.model.stage_memory_mb = budget
        self.model.inference_precision = precision  # type: ignore[assignment]
        results = [self._forward(imgs, k, e, (lo, hi), f, planes, applied)
                   for f in ((1, factor) if region == "edges" else (factor,))]
        maps, stages, used = results[0]
        if region == "edges":
            maps, stages = _merged(results[0][:2], results[1][:2])
        return Prediction(depth=maps.depth, confidence=maps.confidence, kept_mass=maps.kept_mass, stages=stages,
                          theta=applied, planes=used)

    def _forward(self, imgs: torch.Tensor, k: torch.Tensor, e: torch.Tensor, depth_range: tuple[float, float],
                 factor: int, planes: tuple[int, int, int] | None, theta: float
                 ) -> tuple[RunMaps, tuple[StagePrediction, ...], tuple[int, ...]]:
        """One forward on (V, 3, H, W) ``imgs`` enlarged ``factor`` times: the final maps and the stages at the
        images' pixels, and the plane counts used (``planes``, or the default at the network's size)."""
        height, width = imgs.shape[-2:]
        lo, hi = depth_range
        if factor > 1:
            imgs, k = _enlarged(imgs, k, factor)
        if planes is None:
            length = epipolar_length_px(k[0].numpy(), e[0].numpy(), k[1].numpy(), e[1].numpy(), lo, hi)
            planes = default_planes(self._trained.num_hypotheses, self.card, [length])
        model = self.model
        model.config = replace(self._trained, num_hypotheses=tuple(planes))
        device = next(model.parameters()).device
        try:
            with torch.inference_mode():
                output = model(pad_images(imgs)[None].to(device), k[None].to(device), e[None].to(device),
                               torch.tensor([lo], device=device), torch.tensor([hi], device=device), theta=theta)
        finally:
            model.config = self._trained
        stages = tuple(
            StagePrediction(prob=volumes.prob, hypotheses=volumes.hypotheses, distance=volumes.sdf,
                            depth=on_run_grid(stage.depth, (-(-height // stride), -(-width // stride)), factor))
            for volumes, stage, stride in zip(stage_volumes(output, (height * factor, width * factor), step=factor),
                                              output.stages, STAGE_STRIDES))
        return final_maps(output, (height, width), factor), stages, tuple(planes)


def load(name_or_path: str | Path = "ramvsnet", device: str = "auto") -> Predictor:
    """A :class:`Predictor` for the bundled ``"ramvsnet"`` or ``"casmvsnet"`` weights, or a ``.safetensors`` file.

    Args:
        name_or_path: a bundled model name or a weights file written by ``ramvsnet train`` (or ``import``).
        device: "auto" (CUDA when available), "cpu" or a torch device string.
    """
    from ramvsnet.devices import resolve_device
    from ramvsnet.inference.bundled import MODEL_NAMES, bundled_weights
    from ramvsnet.models.weights import load_model, read_card

    path = bundled_weights(str(name_or_path)) if str(name_or_path) in MODEL_NAMES else Path(name_or_path)
    return Predictor(load_model(path, device=resolve_device(device, "device")), weights=path, card=read_card(path))
