"""Consistency levels vs a brute-force per-pixel reference; strictest-level averaging; view-count conditions."""

from __future__ import annotations

import numpy as np
import torch

from ramvsnet.pointcloud.consistency import Reprojection
from ramvsnet.pointcloud.levels import ConsistencyLevel, apply_levels, dynamic_levels


def _reference(depth, err, rel, rdepth, valid, levels):
    """Per pixel loop: first level with ≥ min_views agreeing sources; average with those sources only."""
    m = depth.shape[0]
    out = np.zeros(m)
    level = np.full(m, -1)
    for p in range(m):
        for i, lvl in enumerate(levels):
            agree = [s for s in range(err.shape[0]) if valid[s, p] and err[s, p] < lvl.max_reproj_px
                     and rel[s, p] < lvl.max_rel_depth]
            if len(agree) >= lvl.min_views:
                level[p] = i
                out[p] = (depth[p] + sum(rdepth[s, p] for s in agree)) / (1 + len(agree))
                break
    return out, level


def test_dynamic_levels_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    s, m = 10, 200
    depth = rng.uniform(500, 600, m)
    err = rng.uniform(0, 3, (s, m))
    rel = rng.uniform(0, 0.01, (s, m))
    valid = rng.random((s, m)) > 0.1
    rdepth = depth * (1 + rng.uniform(-0.01, 0.01, (s, m)))
    levels = dynamic_levels()
    t = torch.from_numpy
    result = apply_levels(t(depth), Reprojection(torch.arange(m), t(valid), t(err), t(rel), t(rdepth)), levels)
    ref_depth, ref_level = _reference(depth, err, rel, rdepth, valid, levels)
    assert (result.level.numpy() == ref_level).all()
    assert 0 < result.mask.sum() < m
    np.testing.assert_allclose(result.depth.numpy(), ref_depth, rtol=1e-12)


def test_average_uses_strictest_passed_level() -> None:
    # Pixel 0: two sources agree tightly (level 0), a third only loosely: the loose one must not be averaged.
    levels = (ConsistencyLevel(2, 0.5, 0.001), ConsistencyLevel(3, 2.0, 0.01))
    err = torch.tensor([[0.1], [0.2], [1.5]], dtype=torch.float64)
    rel = torch.tensor([[1e-4], [1e-4], [5e-3]], dtype=torch.float64)
    rdepth = torch.tensor([[101.0], [99.0], [130.0]], dtype=torch.float64)
    valid = torch.ones(3, 1, dtype=torch.bool)
    result = apply_levels(torch.tensor([100.0], dtype=torch.float64),
                          Reprojection(torch.arange(1), valid, err, rel, rdepth), levels)
    assert result.level.item() == 0 and result.agreeing.item() == 2
    assert result.depth.item() == 100.0  # (100 + 101 + 99) / 3, not including 130


def test_view_count_condition_can_hold_and_fail() -> None:
    levels = (ConsistencyLevel(3, 1.0, 0.01),)
    ok = torch.zeros(4, 2, dtype=torch.float64)
    valid = torch.tensor([[True, True], [True, True], [True, False], [False, False]])
    result = apply_levels(torch.tensor([10.0, 10.0], dtype=torch.float64),
                          Reprojection(torch.arange(2), valid, ok, ok, torch.full((4, 2), 10.0, dtype=torch.float64)),
                          levels)
    assert result.mask.tolist() == [True, False]  # 3 agreeing views hold; 2 fail
