"""``ramvsnet eval`` on a tiny run with its GT scene; a GT in another frame exits 2."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from ramvsnet.cli import main
from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene


def test_eval_and_theta_ablation(tmp_path, capsys) -> None:
    rig = make_rig(4, 32, 40)
    scene = write_sphere_scene(tmp_path / "scene", rig)
    run = write_run(tmp_path / "run", rig, volumes=True, scene=str(scene))
    assert main(["fuse", str(run), "--min-views", "2", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(run), "--theta", "0.1,1.0", "--max-dist", "20"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["depth"]["all"]["mae"] < 1e-3
    assert out["points_dtu"]["accuracy"] < 1.5
    assert [row["theta"] for row in out["theta_ablation"]] == [0.1, 1.0]
    assert json.loads((run / "metrics.json").read_text()) == out


def test_gt_in_another_frame_exits_2(tmp_path, capsys) -> None:
    rig = make_rig(3, 24, 32)
    scene = write_sphere_scene(tmp_path / "scene", rig)
    trimesh.PointCloud(np.random.default_rng(0).uniform(1e5, 2e5, (100, 3))).export(scene / "gt" / "points.ply")
    run = write_run(tmp_path / "run", rig)
    assert main(["eval", str(run), "--gt", str(scene)]) == 2
    assert "another unit or frame" in capsys.readouterr().err
