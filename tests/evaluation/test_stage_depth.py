"""Each stage's own depth against GT: the expectation over its planes, and whether its window holds GT."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.evaluation.stage_depth import stage_depth, stage_depth_metrics
from ramvsnet.inference.run_folder import RunFolder, StageVolumes, write_volumes
from tests.pointcloud.sphere_rig import make_rig, sphere_volumes, write_run, write_sphere_scene


def _shifted(stage: StageVolumes, shift: float, step: int = 1) -> StageVolumes:
    """The stage moved ``shift`` mm back along every ray, at 1/``step`` of the resolution: stage pixel j is the run's
    pixel step·j, where the network's stage grids sit (a stage cut half a stage pixel off, at step·j + step/2, is
    scored 11.9 mm off instead of 3 below, so the test tells the two apart)."""
    cut = (slice(None), slice(0, None, step), slice(0, None, step))
    return StageVolumes(np.ascontiguousarray(stage.prob[cut]), np.ascontiguousarray(stage.sdf[cut]),
                        np.ascontiguousarray(stage.hypotheses[cut]) + np.float32(shift))


def test_expectation_is_the_probability_weighted_depth() -> None:
    hypotheses = np.broadcast_to(np.array([10.0, 12.0, 14.0])[:, None, None], (3, 1, 2)).astype(np.float32)
    prob = np.array([[[1.0, 0.25]], [[0.0, 0.5]], [[0.0, 0.25]]], np.float32)
    depth = stage_depth(StageVolumes(prob=prob, sdf=None, hypotheses=hypotheses))
    np.testing.assert_allclose(depth, [[10.0, 12.0]])
    # float16 caches do not sum to exactly 1: the expectation renormalises (0.1 % off at 700 mm is 0.7 mm)
    cached = StageVolumes(prob=np.array([[[0.5005]], [[0.5005]]], np.float32), sdf=None,
                          hypotheses=np.array([[[699.0]], [[701.0]]], np.float32))
    np.testing.assert_allclose(stage_depth(cached), [[700.0]], atol=1e-3)


def test_each_stage_is_scored_at_its_own_size(tmp_path: Path) -> None:
    """Three stages of the sphere: a quarter-size stage 3 mm off with GT inside its ±7 mm window, a half-size one
    20 mm off whose window misses GT, and the exact last stage."""
    rig = make_rig(3, 32, 40)
    scene = load_scene_folder(write_sphere_scene(tmp_path / "scene", rig))
    run = RunFolder.open(write_run(tmp_path / "run", rig, volumes=True, scene=str(scene.root)))
    exact = stage_depth_metrics([(run, scene)])
    assert exact is not None and len(exact) == 1
    assert exact[0].depth.all.median_ae < 1e-3 and exact[0].gt_in_window == 1.0
    assert (exact[0].stage, exact[0].planes, exact[0].height, exact[0].width) == (1, 8, 32, 40)
    assert exact[0].spacing_median == pytest.approx(2.0)
    for view in range(3):
        last = sphere_volumes(rig, view)
        write_volumes(run.volumes_path(view), [_shifted(last, 3.0, step=4), _shifted(last, 20.0, step=2), last],
                      dtype=np.float32)
    coarse, off, fine = stage_depth_metrics([(run, scene)])
    assert (coarse.height, coarse.width, off.height, off.width) == (8, 10, 16, 20)
    assert coarse.depth.all.pixels < off.depth.all.pixels < fine.depth.all.pixels
    assert coarse.depth.all.median_ae == pytest.approx(3.0, abs=0.05) and coarse.gt_in_window == 1.0
    assert off.depth.all.median_ae == pytest.approx(20.0, abs=0.05) and off.gt_in_window == 0.0
    assert fine.depth.all.median_ae < 1e-3 and fine.gt_in_window == 1.0
    assert [s.stage for s in (coarse, off, fine)] == [1, 2, 3]
    assert fine.depth.all.pixels == int((rig.depths > 0).sum())


def test_views_must_hold_the_same_stages(tmp_path: Path) -> None:
    rig = make_rig(2, 16, 20)
    scene = load_scene_folder(write_sphere_scene(tmp_path / "scene", rig))
    run = RunFolder.open(write_run(tmp_path / "run", rig, volumes=True, scene=str(scene.root)))
    last = sphere_volumes(rig, 1)
    write_volumes(run.volumes_path(1), [_shifted(last, 0.0, step=2), last], dtype=np.float32)
    with pytest.raises(InputError, match="stages"):
        stage_depth_metrics([(run, scene)])


def test_runs_without_volumes_have_no_block(tmp_path: Path) -> None:
    rig = make_rig(2, 16, 20)
    scene = load_scene_folder(write_sphere_scene(tmp_path / "scene", rig))
    run = RunFolder.open(write_run(tmp_path / "run", rig, volumes=False, scene=str(scene.root)))
    assert stage_depth_metrics([(run, scene)]) is None


def test_the_run_error_a_stage_window_loses(tmp_path: Path) -> None:
    """The run's depth 10 % off on the left half and 1 % off on the right; stage 2's window misses GT on the left
    only, so it carries the left half's share of the run's summed relative error, and stage 1 (wide) none."""
    rig = make_rig(2, 16, 20)
    scene = load_scene_folder(write_sphere_scene(tmp_path / "scene", rig))
    left = np.zeros(rig.size, bool)
    left[:, : rig.size[1] // 2] = True
    depths = np.where(left, rig.depths * 1.1, rig.depths * 1.01).astype(np.float32)
    run = RunFolder.open(write_run(tmp_path / "run", rig, depths=depths, volumes=True, scene=str(scene.root)))
    for view in range(2):
        exact = sphere_volumes(rig, view)
        coarse = _shifted(exact, 0.0, step=2)  # its window widened to ±100 mm: it holds GT everywhere
        coarse.hypotheses[0] -= 100.0
        coarse.hypotheses[-1] += 100.0
        missed = StageVolumes(exact.prob, exact.sdf, exact.hypotheses + np.where(left, 20.0, 0.0).astype(np.float32))
        write_volumes(run.volumes_path(view), [coarse, missed], dtype=np.float32)
    first, second = stage_depth_metrics([(run, scene)])
    valid = rig.depths > 0
    on_left, on_right = int((valid & left).sum()), int((valid & ~left).sum())
    assert on_left > 0 and on_right > 0
    assert first.error_share_outside == 0.0 and first.abs_rel_outside is None
    assert second.error_share_outside == pytest.approx(0.1 * on_left / (0.1 * on_left + 0.01 * on_right), rel=1e-4)
    assert second.abs_rel_outside == pytest.approx(0.1, rel=1e-4)
    assert second.as_dict()["error_share_outside"] == second.error_share_outside
