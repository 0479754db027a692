"""bench.arithmetic_floor: the FLOP count follows the conv arithmetic and the pixels; the peak probe leaves the
thread count as it found it."""

from __future__ import annotations

import pytest
import torch

from bench import arithmetic_floor as af
from bench.forward import _unfused, build, make_inputs


def test_a_conv_counts_two_flops_per_multiply_add():
    conv = torch.nn.Conv3d(8, 16, 3, padding=1, bias=False)
    x = torch.rand(1, 8, 4, 6, 5)
    assert af.count_gflop(conv, x) == pytest.approx(2 * 8 * 16 * 27 * 4 * 6 * 5 / 1e9)


def test_the_forward_count_grows_with_the_pixels_and_sees_the_distance_branch():
    small = make_inputs(height=64, width=96, views=3)
    large = make_inputs(height=128, width=192, views=3)
    cas = _unfused(build("casmvsnet", planes=(8, 4, 2)))
    ra = _unfused(build("ramvsnet", planes=(8, 4, 2)))
    cas_small, cas_large = af.count_gflop(cas, *small), af.count_gflop(cas, *large)
    assert cas_small > 0
    assert cas_large / cas_small == pytest.approx(4.0, rel=0.02)
    assert af.count_gflop(ra, *small) > cas_small  # the adaptive weights' convs and the two-output heads


def test_the_peak_probe_restores_the_thread_count():
    before = torch.get_num_threads()
    assert af.sgemm_gflops(1, size=128, repeats=2) > 0
    assert torch.get_num_threads() == before
