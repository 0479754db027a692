"""The options of one inference run (:class:`InferenceConfig`), shared by the runner and ``ramvsnet.pipeline``.

Importing this module is light (no torch); checking a config imports the model's constants.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from ramvsnet.config_checks import check_field_types, check_value
from ramvsnet.errors import InputError

__all__ = ["INFERENCE_OPTIONS", "MAX_UPSCALE", "SELF_CHECKED_FIELDS", "UPSCALE_REGIONS", "InferenceConfig",
           "checked_planes", "checked_upscale", "checked_upscale_at"]

#: The largest ``--upscale``: the forward's time and memory grow with its square.
MAX_UPSCALE = 4


def checked_upscale(value: object, source: str, name: str) -> int:
    """``value`` as an upscale factor, an integer 1..:data:`MAX_UPSCALE` (bools refused); InputError naming
    ``source`` and ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_UPSCALE:
        shown = repr(value)
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        raise InputError(source, name, f"must be an integer from 1 to {MAX_UPSCALE}, got {shown}")
    return value


#: Where ``--upscale`` applies: "all" pixels, or the plain forward's depth "edges"
#: (:mod:`ramvsnet.inference.edge_merge`).
UPSCALE_REGIONS = ("all", "edges")


def checked_upscale_at(value: object, source: str, name: str) -> str:
    """``value`` as one of :data:`UPSCALE_REGIONS`; InputError naming ``source`` and ``name`` otherwise."""
    if not isinstance(value, str) or value not in UPSCALE_REGIONS:
        shown = repr(value)
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        raise InputError(source, name, f"must be one of {', '.join(UPSCALE_REGIONS)}, got {shown}")
    return value


#: The option each field of :class:`InferenceConfig` is named by in errors (``progress`` and ``card`` have none).
INFERENCE_OPTIONS: Mapping[str, str] = {
    "num_views": "--views", "theta": "--theta", "fusion_stages": "--fusion-stages", "max_size": "--max-size",
    "save_volumes": "--save-volumes", "precision": "--precision", "views": "--only", "planes": "--planes",
    "fusion_fallback": "--fusion-fallback", "min_kept_mass": "--min-kept-mass", "stage_memory_mb": "--stage-memory-mb",
    "upscale": "--upscale", "upscale_at": "--upscale-at",
}
#: Fields whose own checker refuses a value of the wrong type, with its own message.
SELF_CHECKED_FIELDS = frozenset({"upscale", "upscale_at", "stage_memory_mb"})


def checked_planes(value: object, source: str = "--planes") -> tuple[int, int, int] | None:
    """``value`` as three plane counts: None, ``"N1,N2,N3"`` or a sequence of three integers, each in
    [MIN_PLANES, MAX_PLANES] (:func:`ramvsnet.inference.planes.parse_planes`); InputError naming ``source``
    otherwise."""
    from ramvsnet.inference.planes import parse_planes

    if value is None:
        return None
    if isinstance(value, str):
        return parse_planes(value, source)
    check_value(value, tuple[int, ...], source)
    return parse_planes(",".join(str(int(p)) for p in value), source)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class InferenceConfig:
    """Options of one inference run; :class:`ramvsnet.pipeline.InferConfig` adds the weights, device and output.

    Each field is named after its ``ramvsnet infer`` option, which is also the option an error names.

    Attributes:
        num_views: views per forward pass, the reference included, N ≥ 2; fewer when pair.txt lists fewer sources
            (``--views``).
        theta: fusion threshold on |S| in (0, 1], or None for the model's own (``ModelConfig.theta``; ``--theta``).
        fusion_stages: "all" or "last" (``ModelConfig.fusion_stages``), or None for the model's own
            (``--fusion-stages``).
        max_size: resize so the longer image side is at most this many pixels (≥ 32), or None to keep the scene's
            size (``--max-size``).
        upscale: run the network on the run's images enlarged F times (an integer 1–4; ``--upscale``) and take
            every output back to the run's pixels (network pixel F·j is the run's pixel j): the depth maps keep
            the run's size, each stage's boundary halo, a few of its cells wide, covers F times fewer of the
            run's pixels, and the forward costs about F² as much (``runner.py``).
        upscale_at: "all" (the enlarged forward's maps everywhere) or "edges": both the plain and the enlarged
            forward run, and each pixel takes the enlarged one's maps only near the plain depth map's edges
            (``--upscale-at``; :mod:`ramvsnet.inference.edge_merge`, which merges the volumes of stages 2 and 3
            the same way; stage 1 is the plain forward's); "edges" needs ``upscale`` ≥ 2.
        save_volumes: also write volumes/<id>.npz (float16 probabilities and distances), needed by ``mesh``,
            re-fusion and the workbench (``--save-volumes``).
        precision: "auto" (bf16 on CPUs with native bf16), "bf16" or "fp32" (``--precision``).
        views: reference views to run, or None for all (``--only``).
        progress: show a progress bar (``--quiet`` turns it off).
        fusion_fallback: "all" or "drop" (``ModelConfig.fusion_fallback``), or None for the model's own
            (``--fusion-fallback``).
        min_kept_mass: ε of the guarded rule in [0, 1) (``ModelConfig.fusion_min_kept_mass``), or None for the
            model's own (``--min-kept-mass``).
        planes: hypotheses per stage (N1, N2, N3), each 2-256, or None for the default derived from the weights'
            card (``--planes``; :func:`ramvsnet.inference.planes.default_planes`); given as a list or as the
            string "N1,N2,N3", it is stored as the tuple.
        card: the weights' card (for the default plane counts); empty keeps the trained counts.
        stage_memory_mb: MiB one stage's cost volume, U-Net and heads may take at once, or None (no limit): larger
            stages run in row tiles with halos, same depths, slower (``--stage-memory-mb``;
            ``ramvsnet/models/tiling.py``).

    Raises:
        InputError: on construction, for a value the command line refuses or one not of the field's type (a string
            for a number, a float for a count, a string for a flag), naming its option.
    """

    num_views: int = 5
    theta: float | None = None
    fusion_stages: str | None = None
    max_size: int | None = None
    save_volumes: bool = False
    precision: str = "auto"
    views: tuple[int, ...] | None = None
    progress: bool = True
    planes: tuple[int, int, int] | None = None
    fusion_fallback: str | None = None
    min_kept_mass: float | None = None
    stage_memory_mb: float | None = None
    upscale: int = 1
    upscale_at: str = "all"
    card: dict = field(default_factory=dict, compare=False, repr=False)

    def _option_names(self) -> Mapping[str, str]:
        """Field name → the option its errors name (a field not in it is named by its field name)."""
        return INFERENCE_OPTIONS

    def _self_checked_fields(self) -> frozenset[str]:
        """Fields left out of the type checks: their own checkers refuse a wrong type, with their own messages."""
        return SELF_CHECKED_FIELDS

    def _check_types(self) -> None:
        """Refuse a field value not of the field's declared type (before the range checks, which assume it); the
        plane counts, also accepted as "N1,N2,N3", are stored as a tuple.

        Raises:
            InputError: naming the field's option.
        """
        object.__setattr__(self, "planes", checked_planes(self.planes, self._option_names()["planes"]))
        check_field_types(self, self._option_names(), skip=self._self_checked_fields())

    def __post_init__(self) -> None:
        from ramvsnet.models.cascade import SIZE_MULTIPLE
        from ramvsnet.models.config import FUSION_FALLBACKS, FUSION_STAGES
        from ramvsnet.models.tiling import checked_budget

        self._check_types()
        if self.num_views < 2:
            raise InputError("--views", "", f"needs at least 2 views (a reference and a source), got {self.num_views}")
        if self.theta is not None and not 0.0 < self.theta <= 1.0:
            raise InputError("--theta", "", f"must lie in (0, 1], got {self.theta}")
        if self.fusion_stages is not None and self.fusion_stages not in FUSION_STAGES:
            raise InputError("--fusion-stages", "", f"must be one of {FUSION_STAGES}, got {self.fusion_stages!r}")
        if self.max_size is not None and self.max_size < SIZE_MULTIPLE:
            raise InputError("--max-size", "", f"must be at least {SIZE_MULTIPLE} pixels, got {self.max_size}")
        checked_upscale(self.upscale, "--upscale", "")
        checked_upscale_at(self.upscale_at, "--upscale-at", "")
        if self.upscale_at == "edges" and self.upscale == 1:
            raise InputError("--upscale-at", "edges", "needs --upscale 2 or more (at 1 both forwards are the same)")
        if self.fusion_fallback is not None and self.fusion_fallback not in FUSION_FALLBACKS:
            raise InputError("--fusion-fallback", "",
                             f"must be one of {FUSION_FALLBACKS}, got {self.fusion_fallback!r}")
        if self.min_kept_mass is not None and not 0.0 <= self.min_kept_mass < 1.0:
            raise InputError("--min-kept-mass", "", f"must lie in [0, 1), got {self.min_kept_mass}")
        object.__setattr__(self, "stage_memory_mb", checked_budget(self.stage_memory_mb, "--stage-memory-mb", ""))
        if self.precision not in ("auto", "bf16", "fp32"):
            raise InputError("--precision", "", f"must be auto, bf16 or fp32, got {self.precision!r}")
