"""Photometric confidence against a brute-force per-pixel reference."""

from __future__ import annotations

import math

import torch

from ramvsnet.models.confidence import expected_index, photometric_confidence


def _brute_force(prob):
    b, d, h, w = prob.shape
    out = torch.zeros(b, h, w)
    for bi in range(b):
        for y in range(h):
            for x in range(w):
                p = prob[bi, :, y, x]
                k = sum(i * float(p[i]) for i in range(d))
                j = min(max(math.floor(k), 0), d - 1)
                out[bi, y, x] = sum(float(p[i]) for i in range(j - 1, j + 3) if 0 <= i < d)
    return out


def test_confidence_matches_brute_force():
    prob = torch.softmax(4 * torch.randn(2, 7, 3, 5, generator=torch.Generator().manual_seed(0)), dim=1)
    got = photometric_confidence(prob)
    torch.testing.assert_close(got, _brute_force(prob), rtol=0, atol=1e-5)
    assert bool((got >= 0).all()) and bool((got <= 1).all())


def test_peaked_distribution_has_confidence_one_and_uniform_four_over_d():
    d = 8
    peaked = torch.zeros(1, d, 1, 1)
    peaked[0, 3] = 1.0
    assert float(photometric_confidence(peaked)) == 1.0
    uniform = torch.full((1, d, 1, 1), 1.0 / d)
    assert abs(float(photometric_confidence(uniform)) - 4.0 / d) < 1e-6


def test_explicit_index_is_used():
    d = 8
    prob = torch.zeros(1, d, 1, 1)
    prob[0, 0] = 0.5
    prob[0, 7] = 0.5
    assert abs(float(expected_index(prob)) - 3.5) < 1e-6
    assert float(photometric_confidence(prob)) == 0.0  # window 2..5 holds no mass
    assert float(photometric_confidence(prob, torch.full((1, 1, 1), 7.0))) == 0.5
