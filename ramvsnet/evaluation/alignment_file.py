"""The Tanks and Temples alignment file: a 4×4 similarity transform as 16 numbers in a text file."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError

__all__ = ["read_alignment"]


def read_alignment(path: Path) -> np.ndarray:
    """A Tanks and Temples alignment: a 4×4 similarity transform in a text file.

    Returns:
        The (4, 4) float64 matrix.

    Raises:
        InputError: naming the file: not 16 numbers, a non-finite entry, a last row other than ``0 0 0 1``, or a
            all-zero matrix or a singular 3×3 part.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns on an empty file; the size check below says it
            values = np.loadtxt(path, dtype=np.float64, ndmin=1)
    except (OSError, ValueError, UnicodeDecodeError) as error:
        raise InputError(path, "", f"expected a 4×4 matrix ({error})") from None
    if values.size != 16:
        raise InputError(path, "", f"expected a 4×4 matrix (16 numbers), got {values.size}")
    matrix = values.reshape(4, 4)
    if not np.all(np.isfinite(matrix)):
        raise InputError(path, "matrix", "contains NaN or infinite values")
    if not np.any(matrix):
        raise InputError(path, "matrix", "is all zero; not a similarity transform")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise InputError(path, "row 4", f"must be '0 0 0 1', got '{' '.join(f'{v:g}' for v in matrix[3])}'")
    rot = matrix[:3, :3]
    if abs(np.linalg.det(rot)) <= 1e-12 * max(float(np.abs(rot).max()), 1e-300) ** 3:
        raise InputError(path, "matrix", "the 3×3 part is singular; not a similarity transform")
    return matrix
