"""``infer``: a scene folder → a run folder (per-view depth, confidence and, optionally, volumes)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ramvsnet.errors import InputError

if TYPE_CHECKING:
    from ramvsnet.inference.run_folder import RunInfo
    from ramvsnet.inference.runner import InferenceConfig

__all__ = ["InferConfig", "InferResult", "infer"]


@dataclass(frozen=True)
class InferConfig:
    """Options of :func:`infer` (those of ``ramvsnet infer``; the option each field is named after in errors).

    Attributes:
        model: "ramvsnet" or "casmvsnet": which bundled weights, unless ``weights`` (``--model``).
        weights: a ``.safetensors`` file written by ``ramvsnet train``, or None for the bundled ones (``--weights``).
        num_views: views per reference view, itself included, ≥ 2 (``--views``).
        theta: fusion threshold on |S| in (0, 1], or None for the weights' own (``--theta``).
        fusion_stages: "all" or "last", or None for the weights' own (``--fusion-stages``).
        fusion_fallback: "all" or "drop", or None for the weights' own (``--fusion-fallback``).
        min_kept_mass: ε of the guarded θ rule in [0, 1), or None for the weights' own (``--min-kept-mass``).
        planes: hypotheses per stage (N1, N2, N3), each 2-256, or None for the default derived from the weights'
            card (``--planes``; :func:`ramvsnet.inference.planes.default_planes`).
        max_size: resize so the longer image side is at most this many pixels (≥ 32), or None (``--max-size``).
        save_volumes: also write volumes/<id>.npz, needed by ``mesh``, re-fusion and the workbench
            (``--save-volumes``).
        precision: "auto", "bf16" or "fp32" (``--precision``).
        device: "auto", "cpu", "cuda", "cuda:N" or "mps", checked against this machine (``--device``).
        views: run only these reference views, each once, or None for all (``--only``).
        overwrite: replace an existing run folder (``--overwrite``).
        progress: show a progress bar (``--quiet`` turns it off).

    Raises:
        InputError: on construction, for a value the command line refuses, naming its option.
    """

    model: str = "ramvsnet"
    weights: Path | None = None
    num_views: int = 5
    theta: float | None = None
    fusion_stages: str | None = None
    fusion_fallback: str | None = None
    min_kept_mass: float | None = None
    planes: tuple[int, int, int] | None = None
    max_size: int | None = None
    save_volumes: bool = False
    precision: str = "auto"
    device: str = "auto"
    views: tuple[int, ...] | None = None
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        from ramvsnet.devices import resolve_device
        from ramvsnet.inference.bundled import MODEL_NAMES

        resolve_device(self.device)  # checked before any work
        if self.model not in MODEL_NAMES:
            raise InputError("--model", "", f"must be one of {', '.join(MODEL_NAMES)}, got {self.model!r}")
        if self.weights is not None:
            object.__setattr__(self, "weights", Path(self.weights))
        if self.planes is not None:
            object.__setattr__(self, "planes", tuple(self.planes))
        if self.views is not None:
            views = tuple(self.views)
            if not views:
                raise InputError("--only", "", "needs at least one view id")
            repeated = sorted({view for view in views if views.count(view) > 1})
            if repeated:
                raise InputError("--only", "", f"view {', '.join(map(str, repeated))} given more than once")
            object.__setattr__(self, "views", views)
        self.inference_config()  # the runner's own checks (views, θ, planes, sizes, ...)

    def inference_config(self, card: dict | None = None) -> InferenceConfig:
        """The runner's :class:`~ramvsnet.inference.runner.InferenceConfig` for these options and the weights'
        ``card`` (for the default plane counts)."""
        from ramvsnet.inference.runner import InferenceConfig

        return InferenceConfig(num_views=self.num_views, theta=self.theta, fusion_stages=self.fusion_stages,
                               max_size=self.max_size, save_volumes=self.save_volumes, precision=self.precision,
                               views=self.views, progress=self.progress, planes=self.planes,
                               fusion_fallback=self.fusion_fallback, min_kept_mass=self.min_kept_mass,
                               card=dict(card or {}))


@dataclass(frozen=True)
class InferResult:
    """What :func:`infer` wrote.

    Attributes:
        path: the run folder.
        info: its ``run.json`` (views, size, θ, timings, precision, device).
        weights: the weights file that ran.
    """

    path: Path
    info: RunInfo
    weights: Path


def infer(scene: str | os.PathLike[str], out: str | os.PathLike[str], config: InferConfig | None = None
          ) -> InferResult:
    """Runs the network on every reference view of ``scene`` and writes the run folder ``out``.

    The folder appears complete or not at all (written next to ``out`` and renamed); ``out.lock`` beside it keeps a
    second ``infer`` on the same ``out`` from writing it meanwhile.

    Args:
        scene: a scene folder (images/, cams/, pair.txt).
        out: the run folder to write; refused if it exists unless ``config.overwrite``.
        config: the options; None for the defaults.

    Returns:
        An :class:`InferResult`.

    Raises:
        InputError: ``out`` exists (without ``overwrite``) or is locked by another ``infer``; an invalid scene or
            weights file; a view of ``config.views`` not in the scene.
    """
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.devices import resolve_device
    from ramvsnet.inference.bundled import bundled_weights
    from ramvsnet.inference.runner import infer_scene
    from ramvsnet.io.atomic import atomic_directory
    from ramvsnet.io.output_lock import output_lock
    from ramvsnet.models.weights import load_model, read_card

    config = InferConfig() if config is None else config
    scene, out = Path(scene), Path(out)
    device = resolve_device(config.device)
    with output_lock(out):  # a second infer on the same out fails here instead of losing one result
        if out.exists() and not config.overwrite:
            raise InputError(out, "", "already exists; pass --overwrite to replace it")
        folder = load_scene_folder(scene)
        weights = config.weights if config.weights is not None else bundled_weights(config.model)
        model = load_model(weights, device=device)
        name = "ramvsnet" if model.config.distance_branch else "casmvsnet"
        with atomic_directory(out) as tmp:
            info = infer_scene(folder, model, weights, tmp, config.inference_config(read_card(weights)), name)
    return InferResult(path=out, info=info, weights=weights)
