"""MVSNet view-selection score against a per-point brute force."""

from __future__ import annotations

import math

import numpy as np

from ramvsnet.synth.rig import look_at
from ramvsnet.synth.view_selection import point_visibility, select_sources, view_selection_scores


def _reference_score(points, visibility, centres, i, j):  # noqa: ANN001, ANN202
    total = 0.0
    for p, vi, vj in zip(points, visibility[i], visibility[j]):
        if not (vi and vj):
            continue
        a, b = centres[i] - p, centres[j] - p
        theta = math.degrees(math.acos(max(-1.0, min(1.0, a @ b / (np.linalg.norm(a) * np.linalg.norm(b))))))
        sigma = 1.0 if theta <= 5.0 else 10.0
        total += math.exp(-((theta - 5.0) ** 2) / (2 * sigma**2))
    return total


def test_scores_match_the_brute_force_formula() -> None:
    rng = np.random.default_rng(0)
    points = rng.normal(size=(60, 3)) * 20.0
    angles = np.deg2rad([0.0, 3.0, 6.0, 15.0, 40.0])
    centres = np.stack([600 * np.sin(angles), np.zeros(5), 600 * np.cos(angles)], axis=1)
    visibility = rng.random((5, 60)) > 0.3
    scores = view_selection_scores(points, visibility, centres)
    for i in range(5):
        for j in range(5):
            expected = 0.0 if i == j else _reference_score(points, visibility, centres, i, j)
            assert math.isclose(scores[i, j], expected, rel_tol=1e-9, abs_tol=1e-12)
    pairs = select_sources(scores, count=3)
    assert list(pairs) == [0, 1, 2, 3, 4]
    for view, sources in pairs.items():
        assert len(sources) == 3 and view not in [s for s, _ in sources]
        values = [score for _, score in sources]
        assert values == sorted(values, reverse=True)
    # View 0's best partner is the camera ~5-6 degrees away, not the 3 degree or 40 degree one.
    assert pairs[0][0][0] == 2


def test_point_visibility_uses_the_depth_test() -> None:
    k = np.array([[50.0, 0, 15.5], [0, 50.0, 15.5], [0, 0, 1]])
    extrinsic = look_at(np.array([0.0, 0.0, 100.0]), np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    depth = np.full((1, 32, 32), 100.0, dtype=np.float32)
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -30.0], [500.0, 0.0, 0.0], [0.0, 0.0, 200.0]])
    seen = point_visibility(points, depth, extrinsic[None], k[None])
    assert seen.tolist() == [[True, False, False, False]]  # seen, occluded, outside, behind
