"""Row tiles of a stage (ramvsnet/models/tiling.py): the bands, the receptive field they rely on, and a tiled forward
equal to the whole one."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ramvsnet.models import fused_cost, tiling
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.cost_volume import AdaptiveAggregation
from ramvsnet.models.execution import ExecutionPlan
from ramvsnet.models.heads import DistanceHead, ProbabilityHead
from ramvsnet.models.regularization import CostRegularization
from ramvsnet.models.tiling import HALO_ROWS, ROW_MULTIPLE, row_tiles

from .helpers import plane_batch


@settings(max_examples=200, deadline=None)
@given(blocks=st.integers(1, 80), rows_per_tile=st.integers(1, 700), min_blocks=st.integers(1, 10))
def test_the_kept_bands_partition_the_rows_with_a_halo_inside_every_cut(blocks: int, rows_per_tile: int,
                                                                         min_blocks: int) -> None:
    height, min_kept = blocks * ROW_MULTIPLE, min_blocks * ROW_MULTIPLE
    tiles = row_tiles(height, rows_per_tile, min_kept=min_kept)
    assert tiles[0].out_start == 0 and tiles[-1].out_stop == height
    for before, after in zip(tiles[:-1], tiles[1:]):
        assert before.out_stop == after.out_start  # in order, no gap, no overlap
    for tile in tiles:
        assert tile.out_start % ROW_MULTIPLE == 0 and tile.in_start % ROW_MULTIPLE == 0
        assert 0 <= tile.in_start <= tile.out_start < tile.out_stop <= tile.in_stop <= height
        assert tile.in_start == 0 or tile.out_start - tile.in_start >= HALO_ROWS
        assert tile.in_stop == height or tile.in_stop - tile.out_stop >= HALO_ROWS
        if len(tiles) > 1:
            assert tile.in_stop - tile.in_start <= max(rows_per_tile, 2 * HALO_ROWS + min_kept)
    assert len(tiles) <= -(-height // min_kept)  # no more tiles than bands of min_kept rows
    if rows_per_tile >= height:
        assert len(tiles) == 1


def test_no_budget_or_a_large_one_is_one_tile() -> None:
    assert row_tiles(256, None) == [tiling.RowTile(0, 256, 0, 256)]
    assert len(row_tiles(256, 256)) == 1
    assert tiling.rows_within_budget(None, 1000) is None
    assert tiling.rows_within_budget(1.0, 2**10) == 2**10


def test_the_receptive_field_of_a_stage_lies_within_the_halo() -> None:
    """A change of one row of the cost reaches the heads' outputs only within HALO_ROWS rows: the adaptive weight
    conv, the U-Net and both heads' convs, in float64 with positive weights (every input passes on; the heads'
    convs before softmax and tanh, which would saturate)."""
    torch.manual_seed(0)
    channels, planes, height, width = 8, 4, 160, 16
    agg, unet = AdaptiveAggregation(channels), CostRegularization(channels, 8)
    prob_head, distance_head = ProbabilityHead(8), DistanceHead(8)
    modules = (agg, unet, prob_head, distance_head)
    with torch.no_grad():
        for module in modules:
            module.eval()
            if module is not agg:  # the weight net computes in float32 whatever its input
                module.double()
            for p in module.parameters():
                p.abs_().add_(0.01)
    cost = torch.rand(1, channels, planes, height, width, dtype=torch.float64)

    def heads(c: torch.Tensor) -> torch.Tensor:
        weight = agg.view_weights(c.float()).double()  # the weight net sees the row through its 1×3×3 conv
        trunk = unet(c * weight)
        return torch.cat([prob_head.conv(trunk), distance_head.conv(trunk)], dim=1)

    radius = 0
    with torch.inference_mode():
        before = heads(cost)
        for row in range(80, 80 + ROW_MULTIPLE):  # every phase of the stride-2 grids
            changed = cost.clone()
            changed[:, :, :, row] += 1.0
            rows = torch.nonzero((heads(changed) - before).abs().amax(dim=(0, 1, 2, 4)) > 0).flatten()
            radius = max(radius, row - int(rows.min()), int(rows.max()) - row)
    assert radius <= HALO_ROWS
    assert radius >= HALO_ROWS - ROW_MULTIPLE  # the halo is not far larger than needed


@pytest.mark.parametrize("preset", ["ramvsnet", "casmvsnet"])
@pytest.mark.parametrize("plan", ["fused", "torch"])
def test_a_tiled_forward_equals_the_whole_forward(preset: str, plan: str) -> None:
    """Bit-identical on the fused path (the kernel projects with the whole view's rows); to float32 round-off on
    the torch warps (the reference camera moves with the cut)."""
    if plan == "fused" and not fused_cost.available():
        pytest.skip("fused cost kernels not built")
    torch.manual_seed(0)
    model = CascadeMVSNet(getattr(ModelConfig, preset)(num_hypotheses=(8, 4, 4))).eval()
    batch = plane_batch(views=3, height=512, width=32)
    args = (batch.images, batch.intrinsics, batch.extrinsics, batch.depth_min, batch.depth_max)
    execution = ExecutionPlan.fast(precision="fp32", fused=plan == "fused")
    with torch.inference_mode():
        whole = model(*args, plan=execution)
        model.stage_memory_mb = 0.0  # the smallest tiles: MIN_KEPT_ROWS kept rows each, at every stage
        tiled = model(*args, plan=execution)
        counts = [len(model._row_tiles(execution, 1, c, d, h, 8)) for c, d, h in ((32, 8, 128), (16, 4, 256),
                                                                                  (8, 4, 512))]
    assert counts == [2, 4, 8]
    for a, b in zip(tiled.stages, whole.stages):
        if plan == "fused":
            assert torch.equal(a.prob_volume, b.prob_volume) and torch.equal(a.depth, b.depth)
            assert b.distance_volume is None or torch.equal(a.distance_volume, b.distance_volume)
            continue
        torch.testing.assert_close(a.prob_volume, b.prob_volume, atol=1e-5, rtol=1e-4)
        if b.distance_volume is not None:
            torch.testing.assert_close(a.distance_volume, b.distance_volume, atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(a.depth, b.depth, atol=1e-4 * float(b.interval), rtol=0)


def test_training_and_autograd_never_tile() -> None:
    model = CascadeMVSNet(ModelConfig.casmvsnet(num_hypotheses=(8, 4, 4)))
    model.stage_memory_mb = 0.0
    plan = ExecutionPlan.reference()
    assert len(model._row_tiles(plan, 1, 8, 4, 256, 32)) == 1  # training mode
    model.eval()
    with torch.enable_grad():
        assert len(model._row_tiles(plan, 1, 8, 4, 256, 32)) == 1
    with torch.no_grad():
        assert len(model._row_tiles(plan, 1, 8, 4, 256, 32)) > 1
