"""Tests for ramvsnet.geometry.hypotheses: ranges, spacing, clamping, detaching, stride-consistent upsampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from ramvsnet.geometry.hypotheses import base_interval, refined_hypotheses, stage1_hypotheses, upsample_depth

D_MIN = torch.tensor([425.0, 500.0], dtype=torch.float64)
D_MAX = torch.tensor([935.0, 700.0], dtype=torch.float64)


def test_base_interval_and_stage_spacings_follow_the_paper_ratios() -> None:
    base = base_interval(D_MIN, D_MAX, 64, 4.0)
    torch.testing.assert_close(base, (D_MAX - D_MIN) / (63 * 4))
    hyps = stage1_hypotheses(D_MIN, D_MAX, 64, 3, 5)
    torch.testing.assert_close(hyps[:, 1:] - hyps[:, :-1], (4.0 * base)[:, None, None, None].expand(2, 63, 3, 5))
    with pytest.raises(ValueError):
        base_interval(D_MIN, D_MAX, 1, 4.0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_stage1_spans_range_inclusive_without_copy(dtype: torch.dtype) -> None:
    hyps = stage1_hypotheses(D_MIN.to(dtype), D_MAX.to(dtype), 48, 4, 6)
    assert hyps.shape == (2, 48, 4, 6) and hyps.dtype == dtype
    assert torch.equal(hyps[:, 0], D_MIN.to(dtype)[:, None, None].expand(2, 4, 6))
    assert torch.equal(hyps[:, -1], D_MAX.to(dtype)[:, None, None].expand(2, 4, 6))
    assert (hyps[:, 1:] > hyps[:, :-1]).all()
    assert hyps.stride()[-1] == 0 and hyps.stride()[-2] == 0  # expanded view
    with pytest.raises(ValueError):
        stage1_hypotheses(D_MIN, D_MAX, 1, 4, 6)


@pytest.mark.parametrize("stride", [2, 4])
def test_upsample_reproduces_a_linear_ramp_exactly(stride: int) -> None:
    h, w = 3, 5
    a, bx, by = 600.0, 3.5, -2.25
    ii, jj = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64),
                            indexing="ij")
    coarse = (a + bx * jj + by * ii)[None].expand(2, -1, -1)
    fine = upsample_depth(coarse, h * stride, w * stride)
    y, x = torch.meshgrid(torch.arange(h * stride, dtype=torch.float64),
                          torch.arange(w * stride, dtype=torch.float64), indexing="ij")
    # Fine pixel x sits at coarse x / stride; beyond the last coarse pixel the value is clamped.
    expected = a + bx * (x / stride).clamp(max=w - 1) + by * (y / stride).clamp(max=h - 1)
    torch.testing.assert_close(fine, expected[None].expand(2, -1, -1), atol=1e-12, rtol=0)
    # F.interpolate(align_corners=False) is off by (stride − 1) / (2·stride) coarse pixels under this convention.
    wrong = F.interpolate(coarse[:, None], scale_factor=stride, mode="bilinear", align_corners=False)[:, 0]
    inner = (slice(None), slice(stride, stride * (h - 1) + 1), slice(stride, stride * (w - 1) + 1))
    offset = -(bx + by) * (stride - 1) / (2 * stride)
    torch.testing.assert_close((wrong - fine)[inner], torch.full_like(fine[inner], offset))


def test_upsample_matches_brute_force_with_odd_sizes_and_float32() -> None:
    """Padded stride-2 convs make a 7 × 9 map 4 × 5: stride 2 is inferred, not 7/4."""
    rng = np.random.default_rng(0)
    coarse = rng.uniform(1.0, 2.0, (1, 4, 5))
    fine = upsample_depth(torch.tensor(coarse, dtype=torch.float32), 7, 9)
    assert fine.dtype == torch.float32 and fine.shape == (1, 7, 9)
    for y in range(7):
        for x in range(9):
            cy, cx = min(y / 2, 3), min(x / 2, 4)
            y0, x0 = int(np.floor(cy)), int(np.floor(cx))
            y1, x1 = min(y0 + 1, 3), min(x0 + 1, 4)
            fy, fx = cy - y0, cx - x0
            top = coarse[0, y0, x0] * (1 - fx) + coarse[0, y0, x1] * fx
            bottom = coarse[0, y1, x0] * (1 - fx) + coarse[0, y1, x1] * fx
            assert abs(fine[0, y, x].item() - (top * (1 - fy) + bottom * fy)) < 1e-6
    explicit = upsample_depth(torch.tensor(coarse), 7, 9, stride=2)
    torch.testing.assert_close(explicit.float(), fine)


def test_refined_hypotheses_centre_spacing_and_detach() -> None:
    prev = torch.tensor([[[600.0, 610.0], [620.0, 630.0]], [[550.0, 560.0], [570.0, 580.0]]],
                        dtype=torch.float64, requires_grad=True)
    interval = torch.tensor([2.0, 1.5], dtype=torch.float64)
    hyps = refined_hypotheses(prev, 8, interval, D_MIN, D_MAX, 4, 4)
    assert hyps.shape == (2, 8, 4, 4) and hyps.dtype == torch.float64
    assert not hyps.requires_grad  # no gradient can reach the previous stage's depth
    centre = upsample_depth(prev.detach(), 4, 4)
    torch.testing.assert_close(hyps.mean(dim=1), centre)
    torch.testing.assert_close(hyps[:, 1:] - hyps[:, :-1], interval[:, None, None, None].expand(2, 7, 4, 4))


def test_refined_hypotheses_shift_inside_range_at_both_ends() -> None:
    d_min, d_max = torch.tensor([100.0]), torch.tensor([200.0])
    prev = torch.tensor([[[101.0, 150.0], [199.0, 250.0]]])  # near min, middle, near max, outside
    interval = torch.tensor([4.0])
    hyps = refined_hypotheses(prev, 8, interval, d_min, d_max, 2, 2)
    torch.testing.assert_close(hyps[:, 1:] - hyps[:, :-1], torch.full((1, 7, 2, 2), 4.0))
    assert hyps.min() >= 100.0 and hyps.max() <= 200.0
    assert hyps[0, 0, 0, 0] == 100.0  # shifted up to start at depth_min
    torch.testing.assert_close(hyps[0, :, 0, 1].mean(), torch.tensor(150.0))  # untouched
    assert hyps[0, -1, 1, 0] == 200.0 and hyps[0, -1, 1, 1] == 200.0  # shifted down to end at depth_max
    torch.testing.assert_close(hyps[0, 0, 1, 0], torch.tensor(172.0))


def test_refined_hypotheses_wider_than_range_are_clamped() -> None:
    d_min, d_max = torch.tensor([100.0]), torch.tensor([110.0])
    hyps = refined_hypotheses(torch.full((1, 1, 1), 105.0), 8, torch.tensor([4.0]), d_min, d_max, 2, 2)
    assert torch.equal(hyps[0, :, 0, 0], torch.tensor([100.0, 104.0, 108.0, 110.0, 110.0, 110.0, 110.0, 110.0]))
    with pytest.raises(ValueError):
        refined_hypotheses(torch.ones(1, 1, 1), 0, torch.ones(1), d_min, d_max, 2, 2)
