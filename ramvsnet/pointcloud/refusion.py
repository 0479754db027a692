"""Re-fusing a view's depth for a new θ from its cached volumes (``volumes/<id>.npz``, last stage).

:func:`refuse_depth` computes the same depth as :func:`ramvsnet.models.fusion.theta_fusion` (kept planes
{i : |Sᵢ| ≤ θ}, probabilities renormalised; all planes where none is kept or the kept mass is 0) but with one pass
over the planes and (H, W) accumulators, so 8 planes at 512×640 take a few milliseconds on a CPU.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder

__all__ = ["refuse_depth", "refuse_view"]


def refuse_depth(prob: Tensor, distance: Tensor, hypotheses: Tensor, theta: float) -> Tensor:
    """θ-fused depth of one view.

    Args:
        prob: (D, H, W) softmax probabilities over hypotheses.
        distance: (D, H, W) predicted signed distance, tanh range.
        hypotheses: (D, H, W) hypothesis depths, scene units.
        theta: keep planes with |distance| ≤ theta; in (0, 1].

    Returns:
        (H, W) depth, scene units.
    """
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
    use_kept = kept_den > 0
    return torch.where(use_kept, kept_num / torch.where(use_kept, kept_den, 1.0), all_num / all_den)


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
    depth = refuse_depth(torch.from_numpy(last.prob), torch.from_numpy(last.sdf), torch.from_numpy(last.hypotheses),
                         theta)
    return depth.numpy().astype(np.float32)
