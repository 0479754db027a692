"""Per-stage GT: nearest sampling at pixels s·j and intrinsics consistent with the stride convention."""

from __future__ import annotations

import pytest
import torch

from ramvsnet.errors import InputError
from ramvsnet.geometry.projection import backproject
from ramvsnet.supervision.targets import stage_stride, stage_target, valid_depth_mask


def full_res(b: int = 2, h: int = 16, w: int = 20):
    g = torch.Generator().manual_seed(1)
    depth = 50 + 10 * torch.rand(b, h, w, generator=g)
    mask = torch.rand(b, h, w, generator=g) > 0.3
    k = torch.tensor([[30.0, 0.0, 9.5], [0.0, 31.0, 7.5], [0.0, 0.0, 1.0]]).repeat(b, 1, 1)
    return depth, mask, k


@pytest.mark.parametrize("stride", [1, 2, 4])
def test_stage_target_samples_pixels_s_times_j(stride):
    depth, mask, k = full_res()
    out = stage_target(depth, mask, k, (16 // stride, 20 // stride))
    assert out.stride == stride
    expected_mask = mask[:, ::stride, ::stride]
    assert torch.equal(out.mask, expected_mask)
    torch.testing.assert_close(out.depth, torch.where(expected_mask, depth[:, ::stride, ::stride], 0.0))
    # The stage's pixel j back-projects to the same 3D point as full-resolution pixel s·j.
    fine = backproject(depth, k)[:, :, ::stride, ::stride]
    coarse = backproject(depth[:, ::stride, ::stride].contiguous(), out.intrinsics)
    torch.testing.assert_close(coarse, fine)


def test_no_averaging_across_discontinuities():
    depth = torch.full((1, 16, 16), 10.0)
    depth[:, :, 7:] = 100.0
    k = torch.eye(3).repeat(1, 1, 1)
    out = stage_target(depth, None, k, (4, 4))
    assert set(out.depth.unique().tolist()) <= {10.0, 100.0}


def test_invalid_depth_values_are_masked_and_zeroed():
    depth, mask, k = full_res(1)
    depth[0, 0, 0] = float("nan")
    depth[0, 0, 2] = 0.0
    depth[0, 2, 0] = float("inf")
    mask[:] = True
    out = stage_target(depth, mask, k, (8, 10))
    assert not out.mask[0, 0, 0] and not out.mask[0, 0, 1] and not out.mask[0, 1, 0]
    assert torch.isfinite(out.depth).all() and (out.depth[~out.mask] == 0).all()
    assert torch.equal(valid_depth_mask(depth, None), torch.isfinite(depth) & (depth > 0))


def test_stride_of_odd_sizes_follows_strided_convs():
    assert stage_stride((15, 21), (4, 6)) == 4  # ceil(15/4) = 4, ceil(21/4) = 6
    assert stage_stride((15, 21), (8, 11)) == 2
    with pytest.raises(ValueError):
        stage_stride((16, 20), (5, 5))


def test_missing_gt_is_an_input_error():
    _, mask, k = full_res()
    with pytest.raises(InputError):
        stage_target(None, mask, k, (4, 5))
