"""``infer``: a scene folder → a run folder (per-view depth, confidence and, optionally, volumes)."""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ramvsnet.errors import InputError
from ramvsnet.inference.config import InferenceConfig

if TYPE_CHECKING:
    from ramvsnet.inference.run_folder import RunInfo
    from ramvsnet.predictor import Predictor

_log = logging.getLogger(__name__)

__all__ = ["InferConfig", "InferResult", "infer"]


@dataclass(frozen=True)
class InferConfig(InferenceConfig):
    """Options of :func:`infer`: those of ``ramvsnet infer``, each field named after its option (the option an error
    names).

    Every field of the runner's :class:`~ramvsnet.inference.config.InferenceConfig` (``num_views``, ``theta``,
    ``fusion_stages``, ``fusion_fallback``, ``min_kept_mass``, ``planes``, ``max_size``, ``upscale``, ``upscale_at``,
    ``stage_memory_mb``, ``save_volumes``, ``precision``, ``views``, ``progress``; its ``card`` is filled from the
    weights by :func:`infer`), and:

    Attributes:
        model: "ramvsnet" or "casmvsnet": which bundled weights, unless ``weights`` (``--model``).
        weights: a ``.safetensors`` file written by ``ramvsnet train``, or None for the bundled ones (``--weights``).
        device: "auto", "cpu", "cuda", "cuda:N" or "mps", checked against this machine (``--device``).
        overwrite: replace an existing run folder (``--overwrite``).

    Raises:
        InputError: on construction, for a value the command line refuses, naming its option.
    """

    model: str = "ramvsnet"
    weights: Path | None = None
    device: str = "auto"
    overwrite: bool = False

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
        super().__post_init__()  # the runner's own checks (views, θ, planes, sizes, ...)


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


#: Loaded networks by (weights file, its sha256, device), so that repeated :func:`infer` calls on the same weights
#: (a θ sweep, a benchmark) load them once; a changed file has another digest and is loaded again. Each entry has
#: a lock: a run sets the plane counts and the fusion rule on the network while it runs.
_LOADED: dict[tuple[str, str, str], tuple[Predictor, threading.Lock]] = {}
_LOADED_MAX = 4
_LOADED_LOCK = threading.Lock()


def _loaded_predictor(weights: Path, device: object) -> tuple[Predictor, threading.Lock]:
    """The cached :class:`~ramvsnet.predictor.Predictor` of ``weights`` on ``device`` (loaded on first use)."""
    from ramvsnet.io.digest import sha256_of
    from ramvsnet.models.weights import load_model, read_card
    from ramvsnet.predictor import Predictor

    try:
        key: tuple[str, str, str] | None = (str(Path(weights).resolve()), sha256_of(weights), str(device))
    except OSError:
        key = None  # unreadable: load_model names the file and the problem
    with _LOADED_LOCK:
        if key is None or key not in _LOADED:
            start = time.perf_counter()
            entry = (Predictor(load_model(weights, device=device), weights=Path(weights), card=read_card(weights)),
                     threading.Lock())
            _log.info(f"loaded {weights} on {device} in {time.perf_counter() - start:.2f} s")
            if key is None:
                return entry
            while len(_LOADED) >= _LOADED_MAX:
                _LOADED.pop(next(iter(_LOADED)))
            _LOADED[key] = entry
        return _LOADED[key]


def infer(scene: str | os.PathLike[str], out: str | os.PathLike[str], config: InferConfig | None = None, *,
          predictor: Predictor | None = None) -> InferResult:
    """Runs the network on every reference view of ``scene`` and writes the run folder ``out``.

    The folder appears complete or not at all (written next to ``out`` and renamed); ``out.lock`` beside it keeps a
    second ``infer`` on the same ``out`` from writing it meanwhile.

    The weights are loaded once per file, digest and device and kept for later calls. A loaded ``predictor``
    (:func:`ramvsnet.load`) runs instead of ``config.weights`` / ``config.model``, on its own device; its weights
    file is the one recorded in run.json. Either way the network's configuration is restored after the run.

    Args:
        scene: a scene folder (images/, cams/, pair.txt).
        out: the run folder to write; refused if it exists unless ``config.overwrite``.
        config: the options; None for the defaults.
        predictor: a loaded network to run, or None to load ``config``'s weights.

    Returns:
        An :class:`InferResult`.

    Raises:
        InputError: ``out`` exists (without ``overwrite``) or is locked by another ``infer``; an invalid scene or
            weights file; a view of ``config.views`` not in the scene; a ``predictor`` without a weights file.
    """
    from contextlib import nullcontext

    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.devices import resolve_device
    from ramvsnet.inference.bundled import bundled_weights
    from ramvsnet.inference.runner import infer_scene
    from ramvsnet.io.atomic import atomic_directory
    from ramvsnet.io.output_lock import output_lock

    config = InferConfig() if config is None else config
    scene, out = Path(scene), Path(out)
    if predictor is not None and predictor.weights is None:
        raise InputError("infer", "predictor", "has no weights file to record in run.json; load it with "
                                               "ramvsnet.load(path)")
    device = resolve_device(config.device) if predictor is None else None
    with output_lock(out):  # a second infer on the same out fails here instead of losing one result
        if out.exists() and not config.overwrite:
            raise InputError(out, "", "already exists; pass --overwrite to replace it")
        folder = load_scene_folder(scene)
        if predictor is None:
            weights = config.weights if config.weights is not None else bundled_weights(config.model)
            network, busy = _loaded_predictor(weights, device)
        else:
            weights, network, busy = Path(predictor.weights), predictor, nullcontext()
        model = network.model
        name = "ramvsnet" if model.config.distance_branch else "casmvsnet"
        with busy, atomic_directory(out) as tmp:
            try:
                info = infer_scene(folder, model, weights, tmp, replace(config, card=dict(network.card)), name)
            finally:  # infer_scene sets the plane counts and the fusion rule on the network
                model.config = network.config
    _log.info(f"{name}: {len(info.view_ids)} views of {scene} with {weights}, θ = {info.theta:g}, planes per stage "
              f"{tuple(info.model_config.get('num_hypotheses', ()))}")
    return InferResult(path=out, info=info, weights=weights)
