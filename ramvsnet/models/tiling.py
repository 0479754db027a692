"""Row tiles of a stage: the cost volume, the 3D U-Net and the heads of one stage computed a band of rows at a time.

A stage's working set at inference is a few volumes of (B, C, D, H, W): the cost, the U-Net's first level and its
up-path's output. At 512×640 with float32 convolutions that is about 400 MB at stage 2, and it grows with the pixel
count (2.6 GB at 1216×1600). Every layer from the cost to the heads is local in the image: the adaptive weight net's
1×3×3 conv, the U-Net (3×3×3 convs, three stride-2 levels and their transposed convs) and the 3×3×3 heads. An output
row therefore depends only on the rows within the stack's receptive-field radius of it, :data:`HALO_ROWS`. A tile
that computes rows [in_start, in_stop) and keeps rows [out_start, out_stop), at least :data:`HALO_ROWS` inside every
cut that is not the image border, reproduces the whole-stage volumes on the kept rows; the kept rows of all tiles
cover the image once. Tile starts are multiples of :data:`ROW_MULTIPLE`, so the U-Net's stride-2 grids of a tile
are the whole stage's grids (``tests/models/test_tiling.py`` holds the tiled forward to the whole one and measures
the receptive field against :data:`HALO_ROWS`).

The reference view's feature rows and plane depths are cut to the tile, with the tile's first row as
``SourceViews.row_offset``; the source views stay whole. The fused cost kernel then projects with the whole view's
camera and row numbers, so a tile's cost is bit-identical to those rows of the whole cost, and so are the volumes
(the U-Net and heads compute each kept row from the same inputs); the torch warps move the reference camera's
principal row with the cut instead, equal to float32 round-off.

Tiling costs time, the halo rows computed twice: at stage 2 of 512×640 (256 rows) two tiles compute 2 × 160 rows,
25 % more. A tile keeps at least :data:`MIN_KEPT_ROWS` rows, so no stage costs more than about twice its whole-stage
work, and a budget below that tile's working set is exceeded. It is off by default and set by a per-stage memory
budget (``CascadeMVSNet.stage_memory_mb``, ``ramvsnet infer --stage-memory-mb``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ramvsnet.errors import InputError

__all__ = ["HALO_ROWS", "MIN_KEPT_ROWS", "ROW_MULTIPLE", "RowTile", "checked_budget", "row_tiles",
           "rows_within_budget", "stage_bytes_per_row"]

#: Rows (at the stage's resolution) that a tile computes beyond each cut: at least the receptive-field radius of the
#: weight conv, the U-Net (three stride-2 levels and their transposed convs) and the heads' 3×3×3 convs, which is 31
#: rows over the phases of the stride-2 grids (measured in ``tests/models/test_tiling.py``), rounded up to a multiple
#: of ROW_MULTIPLE.
HALO_ROWS = 32
#: Tile starts and cuts are multiples of this: the U-Net's three stride-2 levels.
ROW_MULTIPLE = 8
#: The fewest rows a tile keeps: below 2 · HALO_ROWS the halos would cost more than twice the kept rows (a budget
#: smaller than such a tile's working set is exceeded rather than paid for with a many-fold slower stage).
MIN_KEPT_ROWS = 2 * HALO_ROWS


@dataclass(frozen=True)
class RowTile:
    """One band of a stage's rows: computed on [in_start, in_stop), kept on [out_start, out_stop)."""

    out_start: int
    out_stop: int
    in_start: int
    in_stop: int

    @property
    def keep(self) -> slice:
        """The kept rows as a slice of the tile's own rows."""
        return slice(self.out_start - self.in_start, self.out_stop - self.in_start)


def row_tiles(height: int, rows_per_tile: int | None, halo: int = HALO_ROWS,
              min_kept: int = MIN_KEPT_ROWS) -> list[RowTile]:
    """Bands of kept rows, each at most ``rows_per_tile`` rows computed (halo included).

    Args:
        height: the stage's rows (a multiple of :data:`ROW_MULTIPLE` for more than one tile).
        rows_per_tile: the most rows one tile may compute, or None for one tile of the whole stage.
        halo: rows computed beyond each inner cut.
        min_kept: the fewest rows a tile keeps (a multiple of :data:`ROW_MULTIPLE`).

    Returns:
        One whole-stage tile when ``rows_per_tile`` is None or covers the stage; otherwise tiles whose kept rows
        partition [0, height) in order. A middle tile computes at most ``max(rows_per_tile, 2 · halo + min_kept)``
        rows.
    """
    whole = [RowTile(0, height, 0, height)]
    if rows_per_tile is None or rows_per_tile >= height or height % ROW_MULTIPLE:
        return whole
    # kept rows of a middle tile: the computed rows less a halo on each side
    kept = max(min_kept, (rows_per_tile - 2 * halo) // ROW_MULTIPLE * ROW_MULTIPLE)
    count = math.ceil(height / kept)
    if count == 1:
        return whole
    # equal bands (multiples of ROW_MULTIPLE), so no tile is a sliver
    step = math.ceil(height / count / ROW_MULTIPLE) * ROW_MULTIPLE
    tiles = []
    for start in range(0, height, step):
        stop = min(height, start + step)
        tiles.append(RowTile(start, stop, max(0, start - halo), min(height, stop + halo)))
    return tiles


def stage_bytes_per_row(batch: int, channels: int, planes: int, width: int, base_channels: int,
                        element_bytes: int) -> int:
    """Bytes of a stage's working set per row of the stage, an estimate for the budget: the cost (``channels``),
    the U-Net's first level and the up-path's output into it (``base_channels`` each) and the coarser levels
    (2b at 1/8 of the voxels, 4b at 1/64, 8b at 1/512: about b/4 + b/16 + b/64), over B · D · W voxels a row."""
    per_voxel = channels + 2 * base_channels + base_channels * (1 / 4 + 1 / 16 + 1 / 64)
    return int(math.ceil(batch * planes * width * per_voxel * element_bytes))


def rows_within_budget(budget_mb: float | None, bytes_per_row: int) -> int | None:
    """The rows a tile may compute within ``budget_mb`` MiB (2²⁰ bytes), or None (no budget: no tiling)."""
    if budget_mb is None:
        return None
    return max(1, int(budget_mb * 2**20 // max(1, bytes_per_row)))


def checked_budget(value: float | None, source: str, field: str) -> float | None:
    """A stage-memory budget as given by a user: None, or a positive finite number of MiB (as float); InputError
    naming ``source`` and ``field`` otherwise."""
    if value is None:
        return None
    try:
        budget = math.nan if isinstance(value, bool) else float(value)
    except (TypeError, ValueError):
        budget = math.nan
    if not (math.isfinite(budget) and budget > 0):
        raise InputError(source, field, f"must be a positive number of MiB, got {value!r}")
    return budget
