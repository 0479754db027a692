"""Point-metric inputs and protocols: observability masks (DTU .mat and .npz), crop volumes and the Tanks and
Temples metrics against direct open3d calls."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ramvsnet.errors import InputError


def test_dtu_obsmask_mat_and_npz_read_the_same(tmp_path: Path) -> None:
    from scipy.io import savemat

    from ramvsnet.evaluation.point_metrics import read_observability_mask

    mask = np.zeros((4, 5, 6), dtype=bool)
    mask[1, 2, 3] = True
    savemat(tmp_path / "ObsMask1_10.mat", {"ObsMask": mask, "BB": np.array([[10.0, 20.0, 30.0], [14.0, 25.0, 36.0]]),
                                           "Res": np.array([[1.0]])})
    np.savez(tmp_path / "obs.npz", mask=mask, origin=np.array([10.0, 20.0, 30.0]), resolution=1.0)
    inside = np.array([[11.5, 22.5, 33.5]])
    outside = np.array([[10.5, 22.5, 33.5]])
    for name in ("ObsMask1_10.mat", "obs.npz"):
        obs = read_observability_mask(tmp_path / name)
        assert obs.contains(inside)[0] and not obs.contains(outside)[0]
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        read_observability_mask(tmp_path / "bad.npz")


def _official_tanks(pred: np.ndarray, gt: np.ndarray, alignment: np.ndarray, crop_file: Path, tau: float
                    ) -> tuple[float, float, float]:
    """The Tanks and Temples toolbox's EvaluateHisto, written out with open3d directly (voxel τ / 2)."""
    import open3d as o3d

    volume = o3d.visualization.read_selection_polygon_volume(str(crop_file))
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pred))
    source.transform(alignment)
    source = volume.crop_point_cloud(source).voxel_down_sample(tau / 2)
    target = volume.crop_point_cloud(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(gt)))
    target = target.voxel_down_sample(tau / 2)
    d1 = np.asarray(source.compute_point_cloud_distance(target))
    d2 = np.asarray(target.compute_point_cloud_distance(source))
    precision, recall = float(np.sum(d1 < tau)) / len(d1), float(np.sum(d2 < tau)) / len(d2)
    return precision, recall, 2 * recall * precision / (recall + precision)


def test_tanks_metrics_are_the_toolbox_open3d_calls(tmp_path: Path) -> None:
    """A tiny cloud through tanks_metrics and through the toolbox's open3d calls: the same P, R and F; a voxel
    holding several points counts once, at their mean (averaging, not the first point)."""
    import json

    from ramvsnet.evaluation.point_metrics import read_crop_volume, tanks_metrics

    rng = np.random.default_rng(3)
    gt = rng.uniform(0.0, 10.0, (3000, 3))
    pred = gt[:2000] + rng.normal(0.0, 0.15, (2000, 3)) + np.array([1.0, -2.0, 0.5])  # noisy, offset
    pred = np.concatenate([pred, rng.uniform(0.0, 12.0, (300, 3)) + np.array([1.0, -2.0, 0.5])])  # outliers
    alignment = np.eye(4)
    alignment[:3, 3] = [-1.0, 2.0, -0.5]
    crop_file = tmp_path / "scene.json"
    crop_file.write_text(json.dumps({
        "class_name": "SelectionPolygonVolume", "version_major": 1, "version_minor": 0,
        "bounding_polygon": [[1.0, 1.0, 0.0], [9.0, 2.0, 0.0], [8.0, 9.0, 0.0], [4.0, 6.0, 0.0], [2.0, 8.0, 0.0]],
        "orthogonal_axis": "Z", "axis_min": 1.0, "axis_max": 8.5}))
    tau = 0.3
    ours = tanks_metrics(pred, gt, tau, alignment=alignment, crop=read_crop_volume(crop_file))
    precision, recall, fscore = _official_tanks(pred, gt, alignment, crop_file, tau)
    assert 0.05 < precision < 0.95 and 0.05 < recall < 0.95  # a case where the steps matter
    assert (ours.precision, ours.recall) == (precision, recall)
    assert ours.fscore == pytest.approx(fscore, rel=1e-12)

    # averaging: two points in one voxel (open3d's grid starts half a voxel below the cloud's minimum) become
    # their midpoint, which lies on a GT point; the first point alone is 0.04 away, beyond τ
    pair = np.array([[0.01, 0.0, 0.0], [0.09, 0.0, 0.0]])
    mid = np.array([[0.05, 0.0, 0.0]])
    assert tanks_metrics(pair, mid, tau=0.03, voxel=0.2).precision == 1.0
    assert tanks_metrics(pair[:1], mid, tau=0.03, voxel=0.2).precision == 0.0


def test_crop_volume_is_open3d_selection_polygon_volume(tmp_path: Path) -> None:
    import json

    import open3d as o3d

    from ramvsnet.evaluation.point_metrics import read_crop_volume

    crop_file = tmp_path / "crop.json"
    crop_file.write_text(json.dumps({
        "class_name": "SelectionPolygonVolume", "version_major": 1, "version_minor": 0,
        "bounding_polygon": [[0.0, 1.0, 1.0], [0.0, 6.0, 2.0], [0.0, 4.0, 7.0]], "orthogonal_axis": "X",
        "axis_min": -1.0, "axis_max": 3.0}))
    points = np.random.default_rng(4).uniform(-2.0, 8.0, (4000, 3))
    official = o3d.visualization.read_selection_polygon_volume(str(crop_file))
    kept = np.asarray(official.crop_in_polygon(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))))
    inside = read_crop_volume(crop_file).contains(points)
    assert 0 < inside.sum() < len(points)
    np.testing.assert_array_equal(np.flatnonzero(inside), np.sort(kept))


def test_a_missing_observability_mask_says_so(tmp_path: Path) -> None:
    from ramvsnet.evaluation.point_metrics import read_observability_mask

    with pytest.raises(InputError, match="no such file") as info:
        read_observability_mask(tmp_path / "nope.mat")
    assert info.value.source == str(tmp_path / "nope.mat")
    with pytest.raises(InputError, match="is not a file"):
        read_observability_mask(tmp_path)
