"""Source visibility (``ramvsnet.evaluation.visibility``): an analytic occluder, and the split of a run's error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.evaluation.visibility import source_visibility, visibility_depth_metrics
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.io.pfm import write_pfm
from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene

H, W, F = 60, 80, 40.0
K = np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]])
OCCLUDER_Z, BACKGROUND_Z, HALF = 5.0, 10.0, 1.0  # a square |x|, |y| < 1 at z = 5 in front of a wall at z = 10


def _camera(x: float) -> np.ndarray:
    """World→camera of a camera at (x, 0, 0) looking down +z."""
    e = np.eye(4)
    e[0, 3] = -x
    return e


def _depth(x: float) -> np.ndarray:
    """(H, W) exact depth of the occluder scene from the camera at (x, 0, 0)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    dx, dy = (u - K[0, 2]) / F, (v - K[1, 2]) / F
    hits = (np.abs(x + OCCLUDER_Z * dx) < HALF) & (np.abs(OCCLUDER_Z * dy) < HALF)
    return np.where(hits, OCCLUDER_Z, BACKGROUND_Z).astype(np.float32)


def test_an_occluders_shadow_is_hidden_from_the_source_and_nothing_else() -> None:
    baseline = 1.0
    ref = _depth(0.0)
    vis = source_visibility(ref, K, _camera(0.0), [(_depth(baseline), K, _camera(baseline))])
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    x, y = (u - K[0, 2]) / F * ref, (v - K[1, 2]) / F * ref
    # the wall point (x, y, 10) is hidden from the source at (b, 0, 0) where the segment to it crosses the square:
    # |(b + x) / 2| < 1 and |y / 2| < 1; the reference sees the wall where |x| ≥ 2 or |y| ≥ 2
    on_wall = ref == BACKGROUND_Z
    shadow = on_wall & (np.abs((baseline + x) / 2) < HALF) & (np.abs(y / 2) < HALF)
    u_src = u - F * baseline / ref  # where each point lands in the source
    inside = (u_src > -0.5) & (u_src < W - 0.5)
    edge = np.zeros_like(shadow)  # pixels within one pixel of the shadow's border, where nearest sampling decides
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= np.roll(shadow, (dy, dx), (0, 1)) != shadow
    clear = ~edge
    assert shadow.sum() > 50 and (shadow & inside).sum() == shadow.sum()
    np.testing.assert_array_equal(vis.hidden[clear], shadow[clear].astype(np.int16))
    np.testing.assert_array_equal(vis.seen[clear], (inside & ~shadow)[clear].astype(np.int16))
    # outside the source's image a point is neither seen nor hidden: a missing view, not a wrong one
    outside = ~inside & clear
    assert outside.sum() > 0 and (vis.seen[outside] == 0).all() and (vis.hidden[outside] == 0).all()


def test_counts_add_over_sources_and_pixels_without_gt_are_marked() -> None:
    ref = _depth(0.0)
    ref[0, :5] = 0.0
    ref[1, 0] = np.nan
    sources = [(_depth(b), K, _camera(b)) for b in (-1.0, 1.0)]
    both = source_visibility(ref, K, _camera(0.0), sources)
    one = [source_visibility(ref, K, _camera(0.0), [s]) for s in sources]
    valid = both.seen >= 0
    assert not valid[0, :5].any() and not valid[1, 0] and valid.sum() == H * W - 6
    np.testing.assert_array_equal(both.seen[valid], one[0].seen[valid] + one[1].seen[valid])
    np.testing.assert_array_equal(both.hidden, one[0].hidden + one[1].hidden)
    # the two shadows lie on opposite sides of the square: no wall pixel is hidden from both
    assert (both.hidden == 2).sum() == 0 and (both.hidden == 1).sum() > 100
    # a source itself: every pixel it sees of its own depth map is seen (tolerance covers nothing else)
    self_vis = source_visibility(ref, K, _camera(0.0), [(_depth(0.0), K, _camera(0.0))])
    assert (self_vis.seen[valid] == 1).all() and (self_vis.hidden == 0).all()


@pytest.fixture(scope="module")
def sphere_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("vis")
    rig = make_rig(5, 32, 40)
    return write_run(root / "run", rig), write_sphere_scene(root / "scene", rig)


def test_a_runs_error_is_split_by_what_its_sources_see(sphere_run: tuple[Path, Path], tmp_path: Path) -> None:
    run_dir, scene_dir = sphere_run
    scene = load_scene_folder(scene_dir)
    info = RunFolder.open(run_dir).info()
    # a run whose depth is 10 % off exactly where some source (of those infer would use) hides the GT point
    work = tmp_path / "run"
    import shutil

    shutil.copytree(run_dir, work)
    hidden_total = 0
    for view_id in info.view_ids:
        sources = [src for src, _ in scene.pairs[view_id]][: info.num_views - 1]
        gt = scene.views[view_id].load_depth()
        vis = source_visibility(gt, scene.views[view_id].cam.intrinsic, scene.views[view_id].cam.extrinsic,
                                [(scene.views[s].load_depth(), scene.views[s].cam.intrinsic,
                                  scene.views[s].cam.extrinsic) for s in sources])
        hidden_total += int((vis.hidden > 0).sum())
        write_pfm(work / "depth" / f"{view_id:08d}.pfm", np.where(vis.hidden > 0, gt * 1.1, gt).astype(np.float32))
    metrics = visibility_depth_metrics([(RunFolder.open(work), scene)])
    assert metrics is not None and metrics.views == len(info.view_ids) and metrics.sources == info.num_views - 1
    assert hidden_total > 0 and metrics.occluded.pixels == hidden_total
    assert metrics.occluded.abs_rel == pytest.approx(0.1, rel=1e-5) and metrics.unoccluded.abs_rel == 0.0
    assert sum(metrics.seen_share) == pytest.approx(1.0)
    assert sum(m.pixels for m in metrics.seen_by) == metrics.occluded.pixels + metrics.unoccluded.pixels
    json.dumps(metrics.as_dict())


def test_views_whose_sources_lack_gt_are_left_out(sphere_run: tuple[Path, Path], tmp_path: Path) -> None:
    run_dir, scene_dir = sphere_run
    import shutil

    scene_copy = tmp_path / "scene"
    shutil.copytree(scene_dir, scene_copy)
    for view in range(1, 5):  # only view 0 keeps GT: no reference has all its sources' GT
        (scene_copy / "depths" / f"{view:08d}.pfm").unlink()
    assert visibility_depth_metrics([(RunFolder.open(run_dir), load_scene_folder(scene_copy))]) is None
