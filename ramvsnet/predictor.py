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

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ramvsnet.config_checks import shown
from ramvsnet.data.transforms import ViewArrays, enlarge_view
from ramvsnet.errors import InputError
from ramvsnet.geometry.stage_grid import stage_stride, to_stage_grid
from ramvsnet.inference.config import checked_upscale, checked_upscale_at
from ramvsnet.inference.edge_merge import RunMaps, depth_edges, merge_at_edges, merge_volumes_at_edges
from ramvsnet.inference.planes import default_planes, epipolar_length_px
from ramvsnet.inference.run_folder import StageVolumes
from ramvsnet.inference.runner import final_maps, on_run_grid, pad_images, stage_volumes
from ramvsnet.io.cam_file import check_extrinsic, check_intrinsic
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
        theta: the θ applied, or None for a network without θ-fusion (casmvsnet).
        planes: hypotheses per stage.
    """

    depth: np.ndarray
    confidence: np.ndarray
    kept_mass: np.ndarray | None
    stages: tuple[StagePrediction, ...]
    theta: float | None
    planes: tuple[int, ...]


_SOURCE = "Predictor.predict"

#: Integer image dtypes accepted, and the value each one's full white is.
_IMAGE_SCALES = {torch.uint8: 255.0, torch.uint16: 65535.0}


def _stacked_views(value: list | tuple, name: str) -> np.ndarray:
    """A list or tuple of per-view arrays (numpy or torch) stacked into one array; InputError when the views'
    shapes differ."""
    views = [item.detach().cpu().numpy() if isinstance(item, torch.Tensor) else np.asarray(item) for item in value]
    shapes = sorted({view.shape for view in views})
    if len(shapes) > 1:
        raise InputError(_SOURCE, name, f"the views must share one size, got shapes {', '.join(map(str, shapes))}")
    return np.stack(views) if views else np.asarray(views)


def _raw_tensor(value: Any, name: str) -> torch.Tensor:
    """``value`` (a numpy array, a torch tensor, or a list of per-view ones) as a CPU tensor of its own dtype."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, (list, tuple)) and any(isinstance(item, (np.ndarray, torch.Tensor)) for item in value):
        value = _stacked_views(value, name)
    try:
        array = np.ascontiguousarray(value)
        return torch.from_numpy(array)
    except (TypeError, ValueError):
        if isinstance(value, (list, tuple)):
            _stacked_views(value, name)  # raises for views of different shapes
        raise InputError(_SOURCE, name, f"must be a numpy array or a torch tensor, got "
                                        f"{type(value).__name__}") from None


def _as_tensor(value: Any, name: str, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``value`` as a CPU tensor of ``dtype`` (cameras: numbers as they are)."""
    return _raw_tensor(value, name).to(dtype)


def _image_values(tensor: torch.Tensor) -> torch.Tensor:
    """Images of any accepted dtype as float32 in [0, 1]: uint8 / 255, uint16 / 65535, floats as they are;
    InputError for other dtypes and for floats that are not finite or outside [0, 1]."""
    if tensor.dtype in _IMAGE_SCALES:
        return tensor.to(torch.float32) / _IMAGE_SCALES[tensor.dtype]
    if not tensor.dtype.is_floating_point:
        raise InputError(_SOURCE, "images", f"must be uint8, uint16 or floating point in [0, 1], got "
                                            f"{str(tensor.dtype).removeprefix('torch.')}")
    values = tensor.to(torch.float32)
    if not bool(torch.isfinite(values).all()):
        raise InputError(_SOURCE, "images", "must be finite")
    if values.numel() and float(values.min()) < 0.0:
        raise InputError(_SOURCE, "images", f"must not be negative, got a minimum of {float(values.min()):g}")
    if values.numel() and float(values.max()) > 1.0:
        raise InputError(_SOURCE, "images", f"floating-point images must lie in [0, 1], got a maximum of "
                                            f"{float(values.max()):g}; divide 0..255 images by 255 (or pass uint8)")
    return values


def _images(images: Any) -> torch.Tensor:
    """(V, H, W, 3) or (V, 3, H, W), uint8, uint16 or float in [0, 1] → (V, 3, H, W) float32 in [0, 1], V ≥ 2."""
    tensor = _raw_tensor(images, "images")
    if tensor.dim() != 4 or 3 not in (tensor.shape[1], tensor.shape[-1]):
        raise InputError(_SOURCE, "images", f"must be (V, H, W, 3) or (V, 3, H, W), got {tuple(tensor.shape)}")
    if tensor.shape[0] < 2:
        raise InputError(_SOURCE, "images", f"needs V ≥ 2 views (the reference and at least one source), "
                                            f"got {tensor.shape[0]}")
    if tensor.shape[1] != 3:
        tensor = tensor.permute(0, 3, 1, 2)
    return _image_values(tensor).contiguous()


def _check_view(check: Callable[[str, np.ndarray], None], name: str, view: int, matrix: np.ndarray) -> None:
    """Run one of the cam-file reader's checks (:mod:`ramvsnet.io.cam_file`) on view ``view``'s ``matrix``,
    re-raising its InputError as ``Predictor.predict: <name>: view <view>: <what is wrong>``."""
    try:
        check(name, matrix)
    except InputError as error:
        raise InputError(_SOURCE, name, f"view {view}: {error.message}") from None


def _check_cameras(intrinsics: torch.Tensor, extrinsics: torch.Tensor) -> None:
    """Refuse (V, 3, 3) ``intrinsics`` and (V, 4, 4) ``extrinsics`` that are not finite, or that a cam file would
    not hold (singular K, a focal length that is not positive or a last row other than ``0 0 1``; R not a rotation,
    a last row other than ``0 0 0 1``)."""
    for name, tensor in (("intrinsics", intrinsics), ("extrinsics", extrinsics)):
        if not bool(torch.isfinite(tensor).all()):
            raise InputError(_SOURCE, name, "cameras must be finite")
    for view, (k, e) in enumerate(zip(intrinsics.double().numpy(), extrinsics.double().numpy())):
        _check_view(check_intrinsic, "intrinsics", view, k)
        _check_view(check_extrinsic, "extrinsics", view, e)


def _checked_planes(planes: object) -> tuple[int, int, int] | None:
    """``planes`` as three plane counts by ``InferenceConfig``'s rules (:func:`ramvsnet.inference.config.
    checked_planes`: ``"N1,N2,N3"`` or a sequence of three integers, each in its range), a tensor taken as its
    list; None stays None."""
    from ramvsnet.inference.config import checked_planes

    if isinstance(planes, torch.Tensor):
        planes = planes.tolist()
    try:
        return checked_planes(planes, "planes")
    except InputError as error:
        raise InputError(_SOURCE, "planes", error.message) from None


def _checked_theta(theta: object) -> float | None:
    """``theta`` as a float in (0, 1] (bools and non-numbers refused); None stays None."""
    if theta is None:
        return None
    if isinstance(theta, (bool, np.bool_)) or not isinstance(theta, numbers.Real) \
            or not (math.isfinite(float(theta)) and 0.0 < float(theta) <= 1.0):
        raise InputError(_SOURCE, "theta", f"must be a number in (0, 1], got {shown(theta)}")
    return float(theta)


def _checked_factor(upscale: object) -> int:
    """``upscale`` as an upscale factor (:func:`ramvsnet.inference.config.checked_upscale`), any integer type
    (numpy's included, bools refused)."""
    if isinstance(upscale, numbers.Integral) and not isinstance(upscale, (bool, np.bool_)):
        upscale = int(upscale)
    return checked_upscale(upscale, _SOURCE, "upscale")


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

        Every argument is checked before any work: a mistake raises :class:`ramvsnet.errors.InputError` naming it
        (``Predictor.predict: intrinsics: view 2: ...``). The cameras must be what a cam file may hold
        (:mod:`ramvsnet.io.cam_file`), with positive focal lengths.

        Args:
            images: (V, H, W, 3) or (V, 3, H, W), uint8, uint16 or float in [0, 1] (a list of per-view arrays of one
                size is stacked); view 0 is the reference.
            intrinsics: (V, 3, 3) pixel intrinsics (pixel centres at integer coordinates).
            extrinsics: (V, 4, 4) world→camera, scene units.
            depth_range: (depth_min, depth_max) of the reference view, scene units.
            theta: θ override in (0, 1]; None = the weights'. Refused for a network without θ-fusion (casmvsnet).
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
        factor = _checked_factor(upscale)
        region = checked_upscale_at(upscale_at, _SOURCE, "upscale_at")
        if region == "edges" and factor == 1:
            raise InputError(_SOURCE, "upscale_at", "'edges' needs upscale 2 or more")
        k = _as_tensor(intrinsics, "intrinsics")
        e = _as_tensor(extrinsics, "extrinsics")
        if tuple(k.shape) != (v, 3, 3):
            raise InputError(_SOURCE, "intrinsics", f"must be ({v}, 3, 3), got {tuple(k.shape)}")
        if tuple(e.shape) != (v, 4, 4):
            raise InputError(_SOURCE, "extrinsics", f"must be ({v}, 4, 4), got {tuple(e.shape)}")
        _check_cameras(k, e)
        try:
            lo, hi = (float(x) for x in depth_range)
        except (TypeError, ValueError):
            raise InputError(_SOURCE, "depth_range", f"must be (min, max), got {depth_range!r}") from None
        planes = _checked_planes(planes)
        if precision not in ("auto", "bf16", "fp32"):
            raise InputError(_SOURCE, "precision", f"must be auto, bf16 or fp32, got {precision!r}")
        budget = checked_budget(stage_memory_mb, _SOURCE, "stage_memory_mb")
        applied = self._theta(_checked_theta(theta))
        self.model.stage_memory_mb = budget
        self.model.inference_precision = precision  # type: ignore[assignment]
        results = [self._forward(imgs, k, e, (lo, hi), f, planes, applied)
                   for f in ((1, factor) if region == "edges" else (factor,))]
        maps, stages, used = results[0]
        if region == "edges":
            maps, stages = _merged(results[0][:2], results[1][:2])
        return Prediction(depth=maps.depth, confidence=maps.confidence, kept_mass=maps.kept_mass, stages=stages,
                          theta=applied if self._trained.fusion else None, planes=used)

    def _theta(self, theta: float | None) -> float:
        """The θ to run with: ``theta``, or the weights' own when None; InputError for a ``theta`` given to a
        network without θ-fusion (``infer --theta`` refuses it the same way)."""
        if theta is None:
            return self._trained.theta
        if not self._trained.fusion:
            held = f"{self.weights} holds" if self.weights is not None else "the model has"
            what = ("casmvsnet weights (no distance branch, no θ-fusion)" if not self._trained.distance_branch
                    else "weights without θ-fusion (fusion off)")
            raise InputError(_SOURCE, "theta", f"does not apply: {held} {what}; call predict without theta")
        return theta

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

    name = str(name_or_path)
    path = bundled_weights(name) if name in MODEL_NAMES else Path(name_or_path)
    if name not in MODEL_NAMES and not path.exists() and not path.suffix:  # a mistyped name, not a file path
        raise InputError(name, "", f"no such weights file, and not a bundled model (one of {', '.join(MODEL_NAMES)})")
    return Predictor(load_model(path, device=resolve_device(device, "device")), weights=path, card=read_card(path))
