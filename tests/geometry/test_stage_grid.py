"""The run grid ↔ stage grid maps (ramvsnet.geometry.stage_grid)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ramvsnet.geometry.stage_grid import from_stage_grid, stage_stride, to_stage_grid
from ramvsnet.inference.run_folder import stage_sizes


@settings(max_examples=40, deadline=None)
@given(st.integers(5, 80), st.integers(5, 80))
def test_every_stage_of_a_run_has_its_stride_and_grid(height: int, width: int) -> None:
    run = np.arange(height * width, dtype=np.float32).reshape(height, width)
    for index, shape in enumerate(stage_sizes((height, width), 3), start=1):
        stride = stage_stride((height, width), shape)
        assert stride == 2 ** (3 - index)
        stage = to_stage_grid(run, stride)
        assert stage.shape == shape
        # stage pixel (j, i) holds the run's pixel (stride·j, stride·i), the network's and training's convention
        assert stage[-1, -1] == run[stride * (shape[0] - 1), stride * (shape[1] - 1)]


def test_a_stage_map_comes_back_at_each_run_pixels_nearest_stage_pixel() -> None:
    stage = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    back = from_stage_grid(stage, 5, 9, 4)  # run columns 0–1 → 0, 2–5 → 1, 6–8 → 2; rows 0–1 → 0, 2–4 → 1
    np.testing.assert_array_equal(back[0], [1, 1, 2, 2, 2, 2, 3, 3, 3])
    np.testing.assert_array_equal(back[:, 0], [1, 1, 4, 4, 4])
    run = np.random.default_rng(0).random((16, 20))
    np.testing.assert_array_equal(to_stage_grid(from_stage_grid(to_stage_grid(run, 4), 16, 20, 4), 4),
                                  to_stage_grid(run, 4))  # a stage pixel's own run pixel gets its value back
    np.testing.assert_array_equal(from_stage_grid(run, 16, 20, 1), run)


def test_a_grid_off_every_integer_stride_is_refused() -> None:
    with pytest.raises(ValueError, match="power-of-two stride"):
        stage_stride((64, 80), (20, 20))
