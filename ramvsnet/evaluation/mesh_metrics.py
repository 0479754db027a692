"""Mesh accuracy and completeness: both surfaces sampled uniformly by area, then nearest distances both ways."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ramvsnet.evaluation.point_metrics import nearest_distances, share_beyond

__all__ = ["MeshMetrics", "mesh_metrics", "sample_surface"]


@dataclass(frozen=True)
class MeshMetrics:
    """accuracy: mean predicted-surface → GT distance; completeness: mean GT → predicted; scene units, each over
    the samples within ``max_dist``; accuracy_dropped / completeness_dropped: the share of the predicted / GT
    samples beyond it (surface where GT has none / GT the prediction does not reach)."""

    accuracy: float
    completeness: float
    overall: float
    accuracy_dropped: float = float("nan")
    completeness_dropped: float = float("nan")


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """(count, 3) points sampled uniformly by area on a triangle mesh (vectorised barycentric sampling)."""
    tri = vertices[faces].astype(np.float64)  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if len(faces) == 0 or area.sum() <= 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(faces), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    t = tri[pick]
    return (1 - s)[:, None] * t[:, 0] + (s * (1 - r2))[:, None] * t[:, 1] + (s * r2)[:, None] * t[:, 2]


def mesh_metrics(pred_vertices: np.ndarray, pred_faces: np.ndarray, gt_vertices: np.ndarray, gt_faces: np.ndarray,
                 samples: int = 100_000, max_dist: float = float("inf")) -> MeshMetrics:
    """Accuracy and completeness of a predicted mesh against a GT mesh over ``samples`` points per surface."""
    pred = sample_surface(pred_vertices, pred_faces, samples, seed=0)
    gt = sample_surface(gt_vertices, gt_faces, samples, seed=1)
    acc_d = nearest_distances(pred, gt)
    comp_d = nearest_distances(gt, pred)
    dropped = (share_beyond(acc_d, max_dist), share_beyond(comp_d, max_dist))
    acc_d, comp_d = acc_d[acc_d <= max_dist], comp_d[comp_d <= max_dist]
    acc = float(acc_d.mean()) if len(acc_d) else float("nan")
    comp = float(comp_d.mean()) if len(comp_d) else float("nan")
    return MeshMetrics(accuracy=acc, completeness=comp, overall=(acc + comp) / 2, accuracy_dropped=dropped[0],
                       completeness_dropped=dropped[1])
