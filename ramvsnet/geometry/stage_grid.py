"""Maps between a run's pixel grid and a cascade stage's coarser grid.

Stage s of S runs at 1/stride of the run's resolution, stride = 2^(S−s), and its pixel j sits at the run's pixel
stride·j (docs/ARCHITECTURE.md, "Conventions"): the features are made by stride-2 convolutions, and training takes
each stage's GT at exactly those pixels (:mod:`ramvsnet.supervision.targets`). A run-resolution map therefore
reaches a stage by keeping every stride-th row and column, and a stage map comes back to the run's grid by giving
each run pixel the value of its nearest stage pixel. (A half-pixel ``cv2.resize`` would sample stride·j + stride/2
instead, half a stage pixel off the stage's own grid.)
"""

from __future__ import annotations

import numpy as np

__all__ = ["from_stage_grid", "stage_stride", "to_stage_grid"]


def stage_stride(run_shape: tuple[int, ...], stage_shape: tuple[int, ...]) -> int:
    """The stride from the run's (H, W) to a stage's (H_s, W_s), the last two entries of each shape: the power of
    two s with ceil(H / s) = H_s and ceil(W / s) = W_s (a run's stage grids are ceilings,
    :func:`ramvsnet.inference.run_folder.stage_sizes`).

    Raises:
        ValueError: no power of two gives the stage's grid.
    """
    (height, width), (h, w) = run_shape[-2:], stage_shape[-2:]
    stride = 1
    while stride <= 2 * max(height, width, 1):
        if -(-height // stride) == h and -(-width // stride) == w:
            return stride
        stride *= 2
    raise ValueError(f"a {h}×{w} stage is not a {height}×{width} run's grid at a power-of-two stride")


def to_stage_grid(run_map: np.ndarray, stride: int) -> np.ndarray:
    """(H, W[, C]) run-resolution map → (⌈H/stride⌉, ⌈W/stride⌉[, C]): the values at the run's pixels stride·j."""
    return run_map[::stride, ::stride]


def from_stage_grid(stage_map: np.ndarray, height: int, width: int, stride: int) -> np.ndarray:
    """(H_s, W_s[, C]) stage map → (height, width[, C]): each run pixel (u, v) takes stage pixel
    (⌊u/stride + ½⌋, ⌊v/stride + ½⌋), the nearest one, clipped to the stage's grid."""
    rows = np.minimum((np.arange(height) + stride // 2) // stride, stage_map.shape[0] - 1)
    cols = np.minimum((np.arange(width) + stride // 2) // stride, stage_map.shape[1] - 1)
    return stage_map[rows][:, cols]
