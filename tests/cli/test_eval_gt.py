"""``eval`` against a scene without ground truth, or against another scene than the run's: one line naming the
scene file and what differs, exit 2, before any metric (nothing written); GT points without GT depth: a warning."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.io.cam_file import read_cam_file, write_cam_file
from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene


@pytest.fixture(scope="module")
def sphere(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(a 4-view 32×40 run, its GT scene)."""
    root = tmp_path_factory.mktemp("eval_gt")
    rig = make_rig(4, 32, 40)
    return write_run(root / "run", rig, scene=str(write_sphere_scene(root / "scene", rig))), root / "scene"


def _edit_cam(scene: Path, view: int, edit: Callable[[np.ndarray, np.ndarray], dict]) -> None:
    """Rewrite one cam file with ``edit(extrinsic, intrinsic)`` (copies, edited in place; returns other fields)."""
    path = scene / "cams" / f"{view:08d}_cam.txt"
    cam = read_cam_file(path)
    extrinsic, intrinsic = np.array(cam.extrinsic), np.array(cam.intrinsic)
    changes = edit(extrinsic, intrinsic)
    write_cam_file(path, replace(cam, extrinsic=extrinsic, intrinsic=intrinsic, **changes))


def _shift(extrinsic: np.ndarray, intrinsic: np.ndarray) -> dict:
    extrinsic[0, 3] += 5.0
    return {}


def _rotate(extrinsic: np.ndarray, intrinsic: np.ndarray) -> dict:
    c, s = np.cos(0.05), np.sin(0.05)
    extrinsic[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ extrinsic[:3, :3]
    return {}


def _focal(extrinsic: np.ndarray, intrinsic: np.ndarray) -> dict:
    intrinsic[0, 0] *= 1.1
    return {}


def _centre(extrinsic: np.ndarray, intrinsic: np.ndarray) -> dict:
    intrinsic[1, 2] += 2.0
    return {}


def _range(extrinsic: np.ndarray, intrinsic: np.ndarray) -> dict:
    return {"depth_min": 150.0}


def _other_scene(views: int, height: int, width: int) -> Callable[[Path, Path], None]:
    def build(scene: Path, target: Path) -> None:
        write_sphere_scene(target, make_rig(views, height, width))
    return build


def _copy_then(edit: Callable[[Path], None]) -> Callable[[Path, Path], None]:
    def build(scene: Path, target: Path) -> None:
        shutil.copytree(scene, target)
        edit(target)
    return build


def _without_gt(target: Path) -> None:
    shutil.rmtree(target / "depths")
    shutil.rmtree(target / "gt")


# name: (how the --gt scene is built from the run's scene; text the one error line must contain)
CASES: dict[str, tuple[Callable[[Path, Path], None], str]] = {
    "no ground truth at all": (_copy_then(_without_gt), "has no ground truth for this run"),
    "fewer views": (_other_scene(3, 32, 40), "pair.txt: view 3: the run has views 0, 1, 2, 3, this scene lacks 3"),
    "other image size": (_other_scene(4, 48, 64), "images: size: 48×64 images, the run was made from 32×40"),
    "camera moved": (_copy_then(lambda t: _edit_cam(t, 2, _shift)),
                     "cams/00000002_cam.txt: view 2 extrinsic: the translation differs"),
    "camera rotated": (_copy_then(lambda t: _edit_cam(t, 1, _rotate)),
                       "cams/00000001_cam.txt: view 1 extrinsic: the rotation differs"),
    "other focal length": (_copy_then(lambda t: _edit_cam(t, 0, _focal)),
                           "cams/00000000_cam.txt: view 0 intrinsic: the focal length"),
    "other principal point": (_copy_then(lambda t: _edit_cam(t, 3, _centre)),
                              "cams/00000003_cam.txt: view 3 intrinsic: the principal point"),
    "other depth range": (_copy_then(lambda t: _edit_cam(t, 0, _range)),
                          "cams/00000000_cam.txt: view 0 depth range"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_unrelated_or_gt_less_scene_is_refused(sphere: tuple[Path, Path], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str], name: str) -> None:
    run, scene = sphere
    build, text = CASES[name]
    gt = tmp_path / "gt_scene"
    build(scene, gt)
    before = sorted(p.name for p in run.rglob("*"))
    capsys.readouterr()
    assert main(["eval", str(run), "--gt", str(gt)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"ramvsnet eval: error: {gt}") and text in lines[0], lines[0]
    assert captured.out == "" and sorted(p.name for p in run.rglob("*")) == before  # no metrics.json


def test_the_runs_own_scene_passes(sphere: tuple[Path, Path], tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    run, scene = sphere
    shutil.copytree(scene, tmp_path / "copy")  # the same scene elsewhere is the same scene
    assert main(["eval", str(run), "--gt", str(tmp_path / "copy")]) == 0
    assert json.loads(capsys.readouterr().out)["depth"]["all"]["mae"] < 1e-3


def test_gt_points_without_gt_depth_warn_that_depth_is_not_scored(sphere: tuple[Path, Path], tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run, scene = sphere
    gt = tmp_path / "points_only"
    shutil.copytree(scene, gt)
    shutil.rmtree(gt / "depths")
    assert main(["eval", str(run), "--gt", str(gt)]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["depth"] == {}
    assert "has no GT depth for the run's views: no depth metrics" in captured.err
