"""The distance branch's own surface: S's zero crossing along each ray, and its metrics over a run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.evaluation.distance_surface import distance_surface_metrics, distance_zero_depth
from ramvsnet.inference.run_folder import RunFolder, StageVolumes, write_volumes
from tests.pointcloud.sphere_rig import make_rig, sphere_volumes, write_run, write_sphere_scene


def _planes(surface: np.ndarray, first: float = 500.0, spacing: float = 2.0, planes: int = 8, tau: float = 2.0
            ) -> tuple[np.ndarray, np.ndarray]:
    """(S, hypotheses), each (D, 1, N): a plane surface at ``surface`` (N,) seen along the ray, S = tanh(dist / τ)."""
    hypo = np.broadcast_to((first + spacing * np.arange(planes))[:, None, None], (planes, 1, len(surface)))
    return np.tanh((surface[None, None] - hypo) / tau), np.ascontiguousarray(hypo)


def test_the_crossing_is_the_surface_between_planes() -> None:
    surface = np.array([500.3, 503.0, 505.9, 510.01, 513.999])
    sdf, hypo = _planes(surface, tau=2.0)  # τ of one spacing: far from linear in S, exact in atanh(S)
    np.testing.assert_allclose(distance_zero_depth(sdf, hypo)[0], surface, atol=1e-4)


def test_a_surface_on_a_plane_and_outside_the_window() -> None:
    sdf, hypo = _planes(np.array([504.0, 499.0, 515.0]))
    sdf[3, 0, 0] = 0.0  # exactly on plane 3
    depth = distance_zero_depth(sdf, hypo)[0]
    assert depth[0] == pytest.approx(506.0 - 2.0)
    assert depth[1] == 0.0 and depth[2] == 0.0  # in front of the first plane, behind the last: no crossing


def test_the_first_crossing_counts() -> None:
    sdf, hypo = _planes(np.array([503.0]))
    sdf[5:, 0, 0] = [0.5, -0.5, -0.5]  # a second + → − change further back
    assert distance_zero_depth(sdf, hypo)[0, 0] == pytest.approx(503.0, abs=1e-4)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match="must both be"):
        distance_zero_depth(np.zeros((4, 2, 2)), np.zeros((4, 2, 3)))


def test_run_metrics_score_the_crossing_and_its_bias(tmp_path: Path) -> None:
    rig = make_rig(3, 24, 30)
    scene = load_scene_folder(write_sphere_scene(tmp_path / "scene", rig))
    run = RunFolder.open(write_run(tmp_path / "run", rig, volumes=True, scene=str(scene.root)))
    metrics = distance_surface_metrics([(run, scene)])
    assert metrics is not None and metrics.views == 3
    on_sphere = int((rig.depths > 0).sum())
    assert metrics.depth.all.pixels == on_sphere and metrics.depth.all.coverage == 1.0
    assert metrics.median_ae < 0.05 and abs(metrics.signed_median) < 0.05  # the analytic S of the sphere
    assert metrics.fused_median_ae == 0.0  # the run's depth maps are the GT
    for view in range(3):  # the same S one millimetre further back along every ray: S puts the surface behind
        exact = sphere_volumes(rig, view)
        write_volumes(run.volumes_path(view), [StageVolumes(exact.prob, exact.sdf, exact.hypotheses + 1.0)],
                      dtype=np.float32)
    behind = distance_surface_metrics([(run, scene)])
    assert behind is not None
    assert behind.signed_median == pytest.approx(1.0, abs=0.05) and behind.median_ae == pytest.approx(1.0, abs=0.05)
    assert behind.depth.all.median_ae == pytest.approx(1.0, abs=0.05) and behind.fused_median_ae == 0.0


def test_runs_without_distance_volumes_have_no_block(tmp_path: Path) -> None:
    rig = make_rig(2, 16, 20)
    scene = load_scene_folder(write_sphere_scene(tmp_path / "scene", rig))
    run = RunFolder.open(write_run(tmp_path / "run", rig, volumes=False, scene=str(scene.root)))
    assert distance_surface_metrics([(run, scene)]) is None
