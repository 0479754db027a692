"""Re-fusing a view's depth for a new θ from its cached volumes (``volumes/<id>.npz``, last stage).

:func:`refuse_depth` computes the same depth as :func:`ramvsnet.models.fusion.theta_fusion` (kept planes
{i : |Sᵢ| ≤ θ}, probabilities renormalised; where the kept mass is ≤ ε, all planes or, with ``fallback="drop"``,
no depth) but with one pass over the planes and (H, W) accumulators, so 8 planes at 512×640 take a few
milliseconds on a CPU. A test keeps the two equal.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder

__all__ = ["refuse_depth", "refuse_depth_and_mass", "refuse_view"]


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
    kept_num = torch.zeros_like(prob[0])
    kept_den = torch.zeros_like(prob[0])
    all_num = torch.zeros_like(prob[0])
    all_den = torch.zeros_like(prob[0])
    scratch = torch.empty_like(prob[0])
    keep = torch.empty(prob.shape[1:], dtype=torch.bool, device=prob.device)
    for i in range(prob.shape[0]):  # D ≈ 8 planes; each step is a whole (H, W) slice
        p, d = prob[i], hypotheses[i]
        torch.mul(p, d, out=scratch)
        all_num += scratch
        all_den += p
        torch.le(distance[i].abs(), theta, out=keep)
        kept_num += scratch * keep
        kept_den += p * keep
    use_kept = kept_den > min_kept_mass
    other = all_num / all_den if fallback == "all" else torch.zeros_like(all_num)
    depth = torch.where(use_kept, kept_num / torch.where(use_kept, kept_den, 1.0), other)
    return depth, kept_den.clamp(0.0, 1.0)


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
