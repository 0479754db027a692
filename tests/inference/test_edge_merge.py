"""The edge mask and merge of ``infer --upscale-at edges`` (ramvsnet/inference/edge_merge.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ramvsnet.inference.edge_merge import EDGE_DILATION, EDGE_STEP, RunMaps, depth_edges, merge_at_edges


def _step_map(near: float, far: float, column: int, shape: tuple[int, int] = (20, 30)) -> np.ndarray:
    depth = np.full(shape, far, np.float32)
    depth[:, :column] = near
    return depth


def test_a_depth_step_is_an_edge_band_of_the_dilated_width():
    """A 10 % step between columns 11 and 12: the 3×3 test marks columns 11 and 12, the dilation 2 more each
    side, and nothing else."""
    edges = depth_edges(_step_map(100.0, 110.0, 12))
    columns = np.flatnonzero(edges.any(axis=0))
    assert columns.tolist() == list(range(11 - EDGE_DILATION, 13 + EDGE_DILATION))
    assert edges[:, columns].all()


def test_steps_below_the_threshold_and_smooth_slopes_are_not_edges():
    assert not depth_edges(_step_map(100.0, 100.0 * (1 + 0.8 * EDGE_STEP), 12)).any()
    assert depth_edges(_step_map(100.0, 100.0 * (1 + 1.2 * EDGE_STEP), 12)).any()
    slope = np.tile(np.linspace(100.0, 130.0, 30, dtype=np.float32), (20, 1))  # 1 % per pixel: 2 % over 3×3
    assert not depth_edges(slope, step=0.03).any()


def test_invalid_depth_is_never_an_edge_nor_makes_one():
    depth = np.full((10, 10), 50.0, np.float32)
    depth[4:6, 4:6] = 0.0  # dropped pixels (θ-fusion's drop fallback)
    depth[0, 0] = np.nan
    assert not depth_edges(depth).any()


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 27), st.floats(1.0, 1000.0), st.floats(0.03, 1.0))
def test_the_mask_is_the_same_for_a_scaled_scene_and_a_mirrored_image(column, near, jump):
    """Relative steps: scaling every depth leaves the mask; so does mirroring the image (no side preferred)."""
    depth = _step_map(near, near * (1 + jump), column)
    edges = depth_edges(depth)
    assert edges.any()
    np.testing.assert_array_equal(depth_edges(depth * 7.5), edges)
    np.testing.assert_array_equal(depth_edges(depth[:, ::-1])[:, ::-1], edges)


def test_merge_takes_the_enlarged_maps_on_the_mask_only():
    rng = np.random.default_rng(0)
    plain, enlarged = (RunMaps(*(rng.random((8, 9), dtype=np.float32) + 1 for _ in range(3))) for _ in range(2))
    mask = rng.random((8, 9)) > 0.5
    merged = merge_at_edges(plain, enlarged, mask)
    for name in ("depth", "confidence", "kept_mass"):
        np.testing.assert_array_equal(getattr(merged, name),
                                      np.where(mask, getattr(enlarged, name), getattr(plain, name)))
    default = merge_at_edges(RunMaps(_step_map(100.0, 110.0, 4, (8, 9)), plain.confidence, None), enlarged)
    assert default.kept_mass is None  # a model without a distance branch
    np.testing.assert_array_equal(default.depth[:, 7:], _step_map(100.0, 110.0, 4, (8, 9))[:, 7:])
    with pytest.raises(ValueError, match="differ in size"):
        merge_at_edges(plain, RunMaps(np.ones((4, 4), np.float32), np.ones((4, 4), np.float32), None))


def test_volumes_merge_on_each_stage_grid_and_stage_one_stays_plain():
    """Stage 2 (stride 2 on a 7×9 run: a 4×5 grid) takes the mask's every second pixel; stage 1 is the plain
    forward's even where the mask is set; differing later plane counts are refused."""
    from ramvsnet.inference.edge_merge import merge_volumes_at_edges
    from ramvsnet.inference.run_folder import StageVolumes

    def volumes(value: float, first_planes: int) -> list[StageVolumes]:
        shapes = [(first_planes, 2, 3), (4, 4, 5), (4, 7, 9)]
        return [StageVolumes(prob=np.full(shape, value, np.float32), sdf=np.full(shape, -value, np.float32),
                             hypotheses=np.full(shape, 10 * value, np.float32)) for shape in shapes]

    edges = np.zeros((7, 9), bool)
    edges[2, 4] = edges[5, 0] = True  # (2, 4) is stage-2 pixel (1, 2); (5, 0) is on no stage-2 pixel
    merged = merge_volumes_at_edges(volumes(1.0, 8), volumes(2.0, 16), edges)
    assert merged[0].prob.shape == (8, 2, 3) and (merged[0].prob == 1.0).all()
    stage2 = np.ones((4, 5))
    stage2[1, 2] = 2.0
    np.testing.assert_array_equal(merged[1].prob, np.broadcast_to(stage2, (4, 4, 5)))
    np.testing.assert_array_equal(merged[1].sdf, -merged[1].prob)
    np.testing.assert_array_equal(merged[2].hypotheses, np.where(edges, 20.0, 10.0)[None].repeat(4, 0))
    other = volumes(2.0, 16)
    other[2] = StageVolumes(prob=np.zeros((8, 7, 9)), sdf=None, hypotheses=np.zeros((8, 7, 9)))
    with pytest.raises(ValueError, match="stage 3"):
        merge_volumes_at_edges(volumes(1.0, 8), other, edges)
