"""Hypothesis-plane counts at inference: ``infer --planes N1,N2,N3`` and the default derived from the weights.

Stage 1 spans the view's whole depth range with N₁ planes, so its spacing grows with the range. A network trained
at one spacing and run on a scene whose range is, relative to its depth, several times wider sees planes several
times farther apart than it learnt to compare, and stage 1 misses the surface (a held-out real scene: 96 instead
of 32 stage-1 planes halved the median error with the same weights).

The default therefore keeps the stage-1 spacing *relative to depth* that the weights were trained at. Training
records it in the card (``trained_relative_spacing``): the median over the training views of

    ρ = (depth_max − depth_min) / ((N₁ − 1) · depth_mid),   depth_mid = (depth_min + depth_max) / 2,

and at inference, for a scene whose views have median range ratio r = (depth_max − depth_min) / depth_mid,

    N₁ = clamp(ceil(r / ρ) + 1, N₁_trained, MAX_PLANES),

with N₂ and N₃ as trained (their spacing follows N₁ through the base interval, so stage 2 and 3 keep their trained
spacing relative to stage 1). Weights without the record (older cards) keep their trained counts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ramvsnet.errors import InputError

__all__ = ["MAX_PLANES", "MIN_PLANES", "default_planes", "parse_planes", "relative_range",
           "training_relative_spacing"]

#: Bounds on the planes of any stage at inference.
MIN_PLANES = 2
MAX_PLANES = 256


def parse_planes(text: str, source: str = "--planes") -> tuple[int, int, int]:
    """``"N1,N2,N3"`` → three plane counts, each an integer in [MIN_PLANES, MAX_PLANES]; InputError otherwise."""
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 3:
        raise InputError(source, "", f"needs three comma-separated plane counts (e.g. 64,32,8), got {text!r}")
    counts = []
    for part in parts:
        if not part.isdigit():
            raise InputError(source, "", f"plane counts must be positive integers, got {text!r}")
        value = int(part)
        if not MIN_PLANES <= value <= MAX_PLANES:
            raise InputError(source, "", f"each stage needs {MIN_PLANES} to {MAX_PLANES} planes, got {value}")
        counts.append(value)
    return counts[0], counts[1], counts[2]


def relative_range(depth_min: float, depth_max: float) -> float:
    """(depth_max − depth_min) / depth_mid of one view, dimensionless."""
    mid = 0.5 * (depth_min + depth_max)
    return (depth_max - depth_min) / mid


def training_relative_spacing(data: Iterable[Path], stage1_planes: int) -> dict[str, float] | None:
    """ρ of the training views (see the module docstring): median, 5th and 95th percentile; None without cams."""
    from ramvsnet.training.data_order import load_training_scenes

    try:
        scenes = load_training_scenes([Path(p) for p in data])
    except InputError:
        return None
    ratios = [relative_range(*view.cam.depth_range) for scene in scenes for view in scene.views.values()]
    if not ratios:
        return None
    rho = np.asarray(ratios, dtype=np.float64) / (stage1_planes - 1)
    return {"median": float(np.median(rho)), "p5": float(np.percentile(rho, 5)),
            "p95": float(np.percentile(rho, 95)), "stage1_planes": float(stage1_planes), "views": float(len(rho))}


def default_planes(trained: Sequence[int], card: dict[str, Any], depth_ranges: Sequence[tuple[float, float]]
                   ) -> tuple[int, int, int]:
    """Plane counts for a scene: trained N₂, N₃; N₁ keeping the trained relative spacing (module docstring).

    Args:
        trained: the weights' ``ModelConfig.num_hypotheses``.
        card: the weights' card (``trained_relative_spacing.median`` is used when present).
        depth_ranges: (depth_min, depth_max) of the scene's views, scene units.
    """
    n1, n2, n3 = (int(n) for n in trained)
    record = card.get("trained_relative_spacing") if isinstance(card, dict) else None
    rho = record.get("median") if isinstance(record, dict) else None
    if not isinstance(rho, (int, float)) or not rho > 0 or not depth_ranges:
        return n1, n2, n3
    ratio = float(np.median([relative_range(lo, hi) for lo, hi in depth_ranges]))
    needed = math.ceil(ratio / float(rho) - 1e-9) + 1
    return min(MAX_PLANES, max(n1, needed)), n2, n3
