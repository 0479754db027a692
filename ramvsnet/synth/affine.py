"""3×3 and 4×4 transforms of many points, by columns.

``x @ M.T`` for (N, 3) points and a 3-column M is slow through BLAS (its inner dimension is 3, and
multithreaded GEMM pays its overhead per call); three broadcast multiply-adds are 5–20× faster here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["apply_linear", "apply_rigid"]


def apply_linear(matrix: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x @ matrix.T``: (N, 3) points, (K, 3) matrix → (N, K), in ``x``'s dtype."""
    m = np.asarray(matrix, dtype=x.dtype)
    return x[:, 0:1] * m[:, 0] + x[:, 1:2] * m[:, 1] + x[:, 2:3] * m[:, 2]


def apply_rigid(transform: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R x + t`` for a (4, 4) (or (3, 4)) transform and (N, 3) points → (N, 3)."""
    return apply_linear(transform[:3, :3], x) + np.asarray(transform[:3, 3], dtype=x.dtype)
