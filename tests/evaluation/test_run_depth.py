"""Pooled run depth metrics, including runs made at a reduced size (``infer --max-size``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.data.transforms import resize_nearest
from ramvsnet.evaluation.run_depth import run_depth_metrics
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.io.pfm import write_pfm
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import save_weights
from tests.scene_factory import write_plane_scene


@pytest.fixture(scope="module")
def half_size_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("half")
    scene = write_plane_scene(root / "scene", num_views=3, height=70, width=90, regions=True)
    torch.manual_seed(0)
    weights = save_weights(CascadeMVSNet(ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4))), root / "w.safetensors")
    run = root / "run"
    assert main(["infer", str(scene), "--out", str(run), "--weights", str(weights), "--views", "3", "--quiet",
                 "--max-size", "45"]) == 0
    return scene, run


def test_gt_is_brought_to_the_prediction_grid(half_size_run: tuple[Path, Path]) -> None:
    scene_root, run_root = half_size_run
    scene, run = load_scene_folder(scene_root), RunFolder.open(run_root)
    for view in run.info().view_ids:  # a perfect prediction at the run's size
        write_pfm(run.depth_path(view), resize_nearest(scene.views[view].load_depth(), 35, 45))
    metrics = run_depth_metrics([(run, scene)])
    assert metrics.all.pixels == 3 * 35 * 45 and metrics.all.abs_rel == 0.0
    assert set(metrics.as_dict()) == {"all", "boundary", "textureless", "other"}
    assert metrics.other.pixels + metrics.boundary.pixels <= metrics.all.pixels
    write_pfm(run.depth_path(0), np.full((35, 45), 660.0, np.float32))  # the plane is at 600 mm: +10 %
    assert run_depth_metrics([(run, scene)]).all.abs_rel == pytest.approx(0.1 / 3, rel=1e-4)
    only_first = run_depth_metrics([(run, scene)], views=[0])  # one view: the +10 % one alone
    assert only_first.all.pixels == 35 * 45 and only_first.all.abs_rel == pytest.approx(0.1, rel=1e-4)
    assert run_depth_metrics([(run, scene)], views=[7]) is None


def test_eval_reports_depth_of_a_reduced_size_run(half_size_run: tuple[Path, Path], capsys) -> None:
    import json

    _, run_root = half_size_run
    assert main(["eval", str(run_root)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["depth"]["all"]["pixels"] == 3 * 35 * 45


def test_regions_follow_the_vocabulary_overlap_rule(half_size_run: tuple[Path, Path], tmp_path: Path) -> None:
    """Overlapping masks: a pixel in both counts as boundary only; the three regions partition the GT pixels."""
    import shutil

    from ramvsnet.io.images import write_mask

    scene_src, run_src = half_size_run
    scene_root = tmp_path / "scene"
    shutil.copytree(scene_src, scene_root)
    rng = np.random.default_rng(0)
    boundary, textureless = rng.random((2, 3, 70, 90)) < np.array([0.3, 0.5])[:, None, None, None]
    for view in range(3):
        write_mask(scene_root / "regions" / f"{view:08d}_boundary.png", boundary[view])
        write_mask(scene_root / "regions" / f"{view:08d}_textureless.png", textureless[view])
    run = RunFolder.open(run_src)
    metrics = run_depth_metrics([(run, load_scene_folder(scene_root))])
    small = [(resize_nearest(b, 35, 45), resize_nearest(t, 35, 45)) for b, t in zip(boundary, textureless)]
    assert metrics.boundary.pixels == sum(int(b.sum()) for b, _ in small)
    assert metrics.textureless.pixels == sum(int((t & ~b).sum()) for b, t in small)
    assert metrics.other.pixels == sum(int((~t & ~b).sum()) for b, t in small)
    assert metrics.boundary.pixels + metrics.textureless.pixels + metrics.other.pixels == metrics.all.pixels
    assert list(metrics.as_dict()) == ["all", "boundary", "textureless", "other"]
