"""Re-fusing a view's depth for a new θ from its cached volumes (``volumes/<id>.npz``, last stage).

:func:`refuse_depth` applies the one θ rule, :func:`ramvsnet.models.fusion.fuse_planes` followed by
:func:`ramvsnet.models.fusion.weighted_depth` (kept planes {i : |Sᵢ| ≤ θ}, probabilities renormalised; where the
kept mass is ≤ ε, all planes or, with ``fallback="drop"``, no depth), so it gives the network's depth bit for bit.
It calls the rule on tiles of pixels whose (D, pixels) temporaries stay in the CPU cache: 8 planes at 512×640 take
a few milliseconds on a CPU, as fast as a hand-written one-pass loop and without a second copy of the rule.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.models.fusion import fuse_planes, weighted_depth

__all__ = ["TILE_ALIGN", "TILE_ELEMENTS", "refuse_depth", "refuse_depth_and_mass", "refuse_view"]

#: Volume elements (planes × pixels) per tile of :func:`refuse_depth_and_mass`: 8 planes × 64 rows of 640
#: pixels, 1.3 MB per float32 temporary, which keeps the rule's few temporaries in a CPU's L2/L3 cache.
TILE_ELEMENTS = 8 * 64 * 640
#: Tiles start at multiples of this many pixels, so every pixel meets the same SIMD lane and summation order as in
#: one call over the whole view: the tiled depth equals the untiled rule bit for bit.
TILE_ALIGN = 64


def refuse_depth(prob: Tensor, distance: Tensor, hypotheses: Tensor, theta: float, fallback: str = "all",
                 min_kept_mass: float = 0.0) -> Tensor:
    """θ-fused depth of one view.

    Args:
        prob: (D, H, W) softmax probabilities over hypotheses.
        distance: (D, H, W) predicted signed distance, tanh range.
        hypotheses: (D, H, W) hypothesis depths, scene units.
        theta: keep planes with |distance| ≤ theta; in (0, 1].
        fallback, min_kept_mass: the rule where the kept mass is ≤ ε (``ModelConfig.fusion_fallback`` and
            ``fusion_min_kept_mass``; :func:`ramvsnet.models.fusion.fuse_planes`): ``"all"`` planes or ``"drop"``
            (depth 0).

    Returns:
        (H, W) depth, scene units (0 where dropped).
    """
    return refuse_depth_and_mass(prob, distance, hypotheses, theta, fallback, min_kept_mass)[0]


def refuse_depth_and_mass(prob: Tensor, distance: Tensor, hypotheses: Tensor, theta: float, fallback: str = "all",
                          min_kept_mass: float = 0.0) -> tuple[Tensor, Tensor]:
    """:func:`refuse_depth` and the (H, W) kept probability mass of the planes it kept (the θ diagnostic)."""
    if fallback not in ("all", "drop"):
        raise ValueError(f"fallback must be 'all' or 'drop', got {fallback!r}")
    if not 0.0 < theta <= 1.0:
        raise ValueError(f"theta must lie in (0, 1], got {theta}")
    if prob.shape != distance.shape or prob.shape != hypotheses.shape or prob.dim() != 3:
        raise ValueError(f"volumes must all be (D, H, W); got {tuple(prob.shape)}, {tuple(distance.shape)}, "
                         f"{tuple(hypotheses.shape)}")
    planes, height, width = prob.shape
    flat = [v.reshape(1, planes, 1, height * width) for v in (prob, distance, hypotheses)]  # views when contiguous
    depth = torch.empty(height * width, dtype=torch.promote_types(prob.dtype, hypotheses.dtype), device=prob.device)
    mass = torch.empty(height * width, dtype=prob.dtype, device=prob.device)
    step = max(TILE_ALIGN, TILE_ELEMENTS // planes // TILE_ALIGN * TILE_ALIGN)
    for start in range(0, height * width, step):  # cache-sized tiles of pixels, each one batched call of the rule
        tile = slice(start, start + step)
        fused = fuse_planes(flat[0][..., tile], flat[1][..., tile], theta, fallback,  # type: ignore[arg-type]
                            min_kept_mass)
        depth[tile] = weighted_depth(fused.weights, flat[2][..., tile])[0, 0]
        mass[tile] = fused.kept_mass[0, 0]
    return depth.reshape(height, width), mass.reshape(height, width)


def refuse_view(run: RunFolder, view: int, theta: float) -> np.ndarray:
    """(H, W) float32 depth of ``view`` re-fused with ``theta`` from ``RUN/volumes/<view>.npz``.

    Raises:
        InputError: when the volumes are missing (re-run ``ramvsnet infer --save-volumes``), unreadable or
            inconsistent with run.json (:meth:`RunFolder.read_volumes`), or have no distance volume (casmvsnet,
            or another network's run: θ does not apply, and ``depth/`` is already the plain expectation).
    """
    path = run.volumes_path(view)
    last = run.read_volumes(view, last_only=True)[0]
    if last.sdf is None:
        raise InputError(path, "sdf", "this run has no distance volumes, so θ does not apply (a casmvsnet or "
                                      "another network's run); fuse or eval without --theta")
    config = run.info().model_config if isinstance(run.info().model_config, dict) else {}
    depth = refuse_depth(torch.from_numpy(last.prob), torch.from_numpy(last.sdf), torch.from_numpy(last.hypotheses),
                         theta, str(config.get("fusion_fallback", "all")),
                         float(config.get("fusion_min_kept_mass", 0.0)))
    return depth.numpy().astype(np.float32)
