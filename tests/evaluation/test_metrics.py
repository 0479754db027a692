"""Depth, DTU and Tanks-and-Temples metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from ramvsnet.evaluation.depth_metrics import depth_metrics
from ramvsnet.evaluation.mesh_metrics import mesh_metrics
from ramvsnet.evaluation.point_metrics import CropVolume, ObservabilityMask, dtu_metrics, tanks_metrics


def test_depth_metrics_hand_values() -> None:
    gt = np.array([100.0, 200.0, 0.0, 400.0])
    pred = np.array([101.0, 203.0, 50.0, 400.0])
    m = depth_metrics(pred, gt)
    assert m.pixels == 3
    assert m.mae == pytest.approx(4 / 3) and m.abs_rel == pytest.approx((0.01 + 0.015) / 3)
    assert m.within_1 == pytest.approx(1 / 3) and m.within_2 == pytest.approx(2 / 3) and m.within_4 == 1
    assert m.within_1pct == pytest.approx(1 / 3) and m.within_2pct == 1


def test_dtu_metrics_hand_values() -> None:
    gt = np.array([[0.0, 0, 0], [10, 0, 0], [100, 0, 0]])
    pred = np.array([[1.0, 0, 0], [10, 2, 0], [50, 0, 0]])
    m = dtu_metrics(pred, gt, downsample=0.0, max_dist=20)
    # pred→gt: 1, 2, 40 (cut); gt→pred: 1, 2, 50 (cut)
    assert m.accuracy == pytest.approx(1.5) and m.completeness == pytest.approx(1.5) and m.overall == 1.5
    assert m.accuracy_dropped == pytest.approx(1 / 3) and m.completeness_dropped == pytest.approx(1 / 3)
    assert dtu_metrics(pred, gt, downsample=0.0, max_dist=100).accuracy_dropped == 0.0
    plane = np.array([1.0, 0, 0, -5])  # keep GT with x > 5
    m = dtu_metrics(pred, gt, ground_plane=plane, downsample=0.0)
    assert m.gt_points == 2 and m.completeness == pytest.approx(2.0)
    obs = ObservabilityMask(np.array([[[True]], [[False]]]), np.array([0.0, -2.5, -2.5]), 5.0)  # x in [0, 5) only
    m = dtu_metrics(pred, gt, obs_mask=obs, downsample=0.0)
    assert m.pred_points == 1 and m.accuracy == pytest.approx(1.0)


def test_downsampling_merges_close_points() -> None:
    pts = np.array([[0.0, 0, 0], [0.05, 0, 0], [1, 0, 0]])
    assert dtu_metrics(pts, pts, downsample=0.2).pred_points == 2


def test_tanks_fscore() -> None:
    rng = np.random.default_rng(0)
    cloud = rng.uniform(0, 10, (500, 3))
    assert tanks_metrics(cloud, cloud, tau=0.5).fscore == 1.0
    shifted = tanks_metrics(cloud + np.array([5.0, 0, 0]), cloud, tau=0.01, voxel=1e-6)
    assert shifted.fscore < 0.1
    align = np.eye(4)
    align[0, 3] = -5
    assert tanks_metrics(cloud + np.array([5.0, 0, 0]), cloud, tau=0.5, alignment=align).fscore == 1.0
    crop = CropVolume(np.array([[0.0, 0, 0], [5, 0, 0], [5, 5, 0], [0, 5, 0]]), axis=2, low=0, high=10)
    inside = crop.contains(cloud)
    assert (inside == ((cloud[:, 0] < 5) & (cloud[:, 1] < 5))).all()


def test_mesh_metrics_identical_and_offset() -> None:
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    same = mesh_metrics(sphere.vertices, sphere.faces, sphere.vertices, sphere.faces, samples=5000)
    assert same.accuracy < 0.3
    bigger = mesh_metrics(sphere.vertices * 1.1, sphere.faces, sphere.vertices, sphere.faces, samples=5000)
    assert bigger.accuracy == pytest.approx(1.0, abs=0.2)
    assert same.accuracy_dropped == 0.0 and same.completeness_dropped == 0.0


def test_mesh_metrics_count_the_surface_far_from_gt_that_accuracy_leaves_out() -> None:
    """A second sphere 100 units away, of the same area: half the prediction's samples lie beyond max_dist, so
    accuracy alone (over the near half) cannot tell it from the sphere alone; accuracy_dropped says 0.5."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    twice = trimesh.util.concatenate([sphere, sphere.copy().apply_translation([100.0, 0, 0])])
    alone = mesh_metrics(sphere.vertices, sphere.faces, sphere.vertices, sphere.faces, samples=20000, max_dist=20)
    with_floater = mesh_metrics(twice.vertices, twice.faces, sphere.vertices, sphere.faces, samples=20000,
                                max_dist=20)
    assert with_floater.accuracy == pytest.approx(alone.accuracy, abs=0.05)
    assert with_floater.accuracy_dropped == pytest.approx(0.5, abs=0.02) and alone.accuracy_dropped == 0.0
    assert with_floater.completeness_dropped == 0.0


def test_coverage_and_predicted_only_for_filtered_depth_maps():
    """A dropped pixel (p = 0) counts as an error of g by default; with predicted_only it is left out, and coverage
    says how many GT pixels were predicted."""

    gt = np.full((2, 2), 100.0)
    pred = np.array([[101.0, 100.0], [0.0, 0.0]])
    plain = depth_metrics(pred, gt)
    assert plain.coverage == 0.5 and abs(plain.abs_rel - (0.01 + 0 + 1 + 1) / 4) < 1e-12
    only = depth_metrics(pred, gt, predicted_only=True)
    assert only.coverage == 0.5 and only.pixels == 2 and abs(only.abs_rel - 0.005) < 1e-12
