"""``infer``: a scene folder → a run folder (per-view depth, confidence and, optionally, volumes)."""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ramvsnet.errors import InputError
from ramvsnet.inference.config import INFERENCE_OPTIONS, InferenceConfig

if TYPE_CHECKING:
    from ramvsnet.inference.run_folder import RunInfo
    from ramvsnet.models.config import ModelConfig
    from ramvsnet.predictor import Predictor

_log = logging.getLogger(__name__)

#: What a scene folder holds and a run folder never does (its ground truth and provenance): an ``--out`` holding one
#: of them is not replaced, even with ``--overwrite``.
_SCENE_ONLY_ENTRIES = ("scene.json", "depths", "gt", "sfm", "regions")

#: The option each field of :class:`InferConfig` is named by in errors.
_INFER_OPTIONS: Mapping[str, str] = {**INFERENCE_OPTIONS, "model": "--model", "weights": "--weights",
                                     "overwrite": "--overwrite"}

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
        model: "ramvsnet" or "casmvsnet": which bundled weights, unless ``weights`` (``--model``); None: the
            weights' own model, or "ramvsnet" without ``weights``. Given together with ``weights``, it must be the
            model those weights hold.
        weights: a ``.safetensors`` file written by ``ramvsnet train``, or None for the bundled ones (``--weights``).
        device: "auto", "cpu", "cuda", "cuda:N" or "mps", checked against this machine (``--device``).
        overwrite: replace an existing run folder (``--overwrite``): only an empty folder or one ``infer`` wrote
            (with its run.json), never a scene folder or any other folder.

    Raises:
        InputError: on construction, for a value the command line refuses or one not of the field's type, naming its
            option.
    """

    model: str | None = None
    weights: Path | None = None
    device: str = "auto"
    overwrite: bool = False

    def _option_names(self) -> Mapping[str, str]:
        """Field name → the option its errors name (a field not in it is named by its field name)."""
        return _INFER_OPTIONS

    def _self_checked_fields(self) -> frozenset[str]:
        """Fields left out of the type checks: the runner's, and ``device`` (:func:`ramvsnet.devices.resolve_device`
        takes a ``torch.device`` too)."""
        return super()._self_checked_fields() | {"device"}

    def __post_init__(self) -> None:
        from ramvsnet.devices import resolve_device
        from ramvsnet.inference.bundled import MODEL_NAMES

        self._check_types()  # before the conversions below, which assume the declared types
        resolve_device(self.device)  # checked before any work
        if self.model is not None and self.model not in MODEL_NAMES:
            raise InputError("--model", "", f"must be one of {', '.join(MODEL_NAMES)}, got {self.model!r}")
        if self.weights is not None:
            object.__setattr__(self, "weights", Path(self.weights))
        if self.views is not None:
            views = tuple(int(view) for view in self.views)  # numpy integers as ints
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


def _network_name(config: ModelConfig) -> str:
    """"ramvsnet" for a network with a distance branch, else "casmvsnet" (what run.json records)."""
    return "ramvsnet" if config.distance_branch else "casmvsnet"


def _theta_fusion_options(config: InferConfig) -> dict[str, object]:
    """The θ-fusion options ``config`` sets, by their command-line names (None: the weights' own)."""
    given = {"--theta": config.theta, "--fusion-stages": config.fusion_stages,
             "--fusion-fallback": config.fusion_fallback, "--min-kept-mass": config.min_kept_mass}
    return {option: value for option, value in given.items() if value is not None}


def _check_model_options(model: str | None, fusion_options: dict[str, object], weights: Path, name: str) -> None:
    """Refuse a ``--model`` that the weights file contradicts, and θ-fusion options for a network without θ-fusion.

    Args:
        model: the model asked for alongside an explicit weights file (``--model`` with ``--weights``), or None.
        fusion_options: the θ-fusion options given (:func:`_theta_fusion_options`).
        weights: the weights file that is to run.
        name: the model those weights hold (:func:`_network_name`).

    Raises:
        InputError: naming the weights file and both models, or the first θ-fusion option given.
    """
    if model is not None and model != name:
        raise InputError(weights, "", f"holds {name} weights, but --model {model} was given; drop --model "
                                      f"(the weights choose the network) or pass {name} weights")
    if name == "casmvsnet" and fusion_options:
        option = next(iter(fusion_options))
        raise InputError(option, "", f"does not apply: {weights} holds casmvsnet weights (no distance branch, "
                                     f"no θ-fusion); run without {option}")


def _check_scene_and_out(scene: Path, out: Path) -> None:
    """Refuse an ``out`` that is the scene folder or contains it (replacing it would delete the input). A run
    folder inside the scene folder (``scene/runs/ra``) is allowed: replacing it touches nothing of the scene's.

    Raises:
        InputError: naming ``out`` and the scene folder.
    """
    scene_real, out_real = scene.resolve(), out.resolve()
    if out_real == scene_real:
        raise InputError(out, "", "is the scene folder itself; choose another --out for the run folder")
    if scene_real.is_relative_to(out_real):
        raise InputError(out, "", f"contains the scene folder {scene}; choose an --out that does not hold the input")


def _run_json_problem(folder: Path) -> str | None:
    """None when ``folder`` is a run folder (its run.json a JSON object naming the model and the views), else why
    it is not one."""
    from ramvsnet.inference.run_folder import RUN_JSON

    path = folder / RUN_JSON
    if not path.is_file():
        return f"no {RUN_JSON}"
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, ValueError):  # ValueError: JSONDecodeError and UnicodeDecodeError
        return f"its {RUN_JSON} is not readable JSON"
    if not isinstance(data, dict) or not {"model", "view_ids"} <= set(data):
        return f"its {RUN_JSON} is not a ramvsnet run description"
    return None


def _check_destination(out: Path, overwrite: bool) -> None:
    """Refuse an existing ``out``, unless ``overwrite`` and it is an empty folder or a run folder ``infer`` wrote.

    Anything else (a file, a scene folder, any other non-empty folder) is never replaced: the whole folder would go.

    Raises:
        InputError: naming ``out`` and why it is refused.
    """
    if not (out.exists() or out.is_symlink()):
        return
    if not out.is_dir():
        raise InputError(out, "", "exists and is not a folder; choose another --out")
    entries = sorted(entry.name for entry in out.iterdir())
    scene_entries = [name for name in _SCENE_ONLY_ENTRIES if name in entries]
    if scene_entries:
        raise InputError(out, "", f"holds a scene ({scene_entries[0]}), not a ramvsnet run folder; refusing to "
                                  "replace it: choose a new or empty folder for --out")
    problem = _run_json_problem(out) if entries else None
    if problem is not None:
        raise InputError(out, "", f"is not empty and is not a ramvsnet run folder ({problem}); refusing to replace "
                                  "it: choose a new or empty folder for --out")
    if not overwrite:
        raise InputError(out, "", "already exists; pass --overwrite to replace it")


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
        out: the run folder to write; refused if it exists unless ``config.overwrite`` and it is an empty folder or
            a run folder; never the scene folder, a folder inside it or one that contains it.
        config: the options; None for the defaults.
        predictor: a loaded network to run, or None to load ``config``'s weights.

    Returns:
        An :class:`InferResult`.

    Raises:
        InputError: ``out`` exists (without ``overwrite``; with it, unless it is an empty or run folder), overlaps
            the scene folder or is locked by another ``infer``; an invalid scene or weights file; ``config.model``
            other than the model of ``config.weights``; ``config.theta`` for casmvsnet weights; a view of
            ``config.views`` not in the scene; a ``predictor`` without a weights file.
    """
    from contextlib import nullcontext

    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.devices import resolve_device
    from ramvsnet.inference.bundled import bundled_weights
    from ramvsnet.inference.runner import infer_scene
    from ramvsnet.io.atomic import atomic_directory
    from ramvsnet.io.output_lock import output_lock
    from ramvsnet.models.weights import read_config

    config = InferConfig() if config is None else config
    scene, out = Path(scene), Path(out)
    if predictor is not None and predictor.weights is None:
        raise InputError("infer", "predictor", "has no weights file to record in run.json; load it with "
                                               "ramvsnet.load(path)")
    device = resolve_device(config.device) if predictor is None else None
    _check_scene_and_out(scene, out)
    if predictor is None:
        weights = config.weights if config.weights is not None else bundled_weights(config.model or "ramvsnet")
        asked = config.model if config.weights is not None else None  # without --weights it picks the bundled ones
        _check_model_options(asked, _theta_fusion_options(config), weights, _network_name(read_config(weights)))
    else:  # a loaded predictor runs instead of config.model
        weights = Path(predictor.weights)
        _check_model_options(None, _theta_fusion_options(config), weights, _network_name(predictor.model.config))
    with output_lock(out):  # a second infer on the same out fails here instead of losing one result
        _check_destination(out, config.overwrite)
        folder = load_scene_folder(scene)
        if predictor is None:
            network, busy = _loaded_predictor(weights, device)
        else:
            network, busy = predictor, nullcontext()
        model = network.model
        name = _network_name(model.config)
        with busy, atomic_directory(out) as tmp:
            try:
                info = infer_scene(folder, model, weights, tmp, replace(config, card=dict(network.card)), name)
            finally:  # infer_scene sets the plane counts and the fusion rule on the network
                model.config = network.config
    _log.info(f"{name}: {len(info.view_ids)} views of {scene} with {weights}, θ = {info.theta:g}, planes per stage "
              f"{tuple(info.model_config.get('num_hypotheses', ()))}")
    return InferResult(path=out, info=info, weights=weights)
