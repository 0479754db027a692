"""``ramvsnet check`` refuses what ``infer``/``train`` refuse (a view without sources) and reads the optional files it
reports on (gt/*.ply, scene.json, sfm/*.npy), so a "yes" in its summary means the file is usable."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.pointcloud.ply import write_points
from tests.outputs import assert_check_refuses
from tests.scene_factory import write_plane_scene


def _with_gt(root: Path) -> Path:
    """The plane scene plus gt/mesh.ply (two triangles), gt/points.ply and sfm/ points for every view."""
    import trimesh

    (root / "gt").mkdir()
    mesh = trimesh.Trimesh(vertices=[[0, 0, 600], [1, 0, 600], [0, 1, 600], [1, 1, 600]],
                           faces=[[0, 1, 2], [1, 3, 2]], process=False)
    mesh.export(root / "gt" / "mesh.ply")
    write_points(root / "gt" / "points.ply", np.random.default_rng(0).normal(size=(50, 3)) + [0, 0, 600])
    (root / "sfm").mkdir()
    for view in range(3):
        np.save(root / "sfm" / f"{view:08d}.npy", np.array([[10.0, 12.0, 600.0], [40.0, 30.0, 601.0]], np.float32))
    return root


def _halve(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])


BREAKAGES: dict[str, tuple[Callable[[Path], None], str, str]] = {
    # name: (how to break the scene, the file the message must name, text the message must contain)
    "view without sources": (lambda r: (r / "pair.txt").write_text("3\n0\n0\n1\n1 0 1.0\n2\n1 0 1.0\n"),
                             "pair.txt: view 0", "has no source views"),
    "mesh cut in half": (lambda r: _halve(r / "gt" / "mesh.ply"), "mesh.ply", "PLY"),
    "mesh is garbage": (lambda r: (r / "gt" / "mesh.ply").write_text("not a ply\n"), "mesh.ply", "PLY"),
    "mesh without faces": (lambda r: write_points(r / "gt" / "mesh.ply", np.ones((4, 3))), "mesh.ply", "faces"),
    "points cut in half": (lambda r: _halve(r / "gt" / "points.ply"), "points.ply", "PLY"),
    "points not finite": (lambda r: write_points(r / "gt" / "points.ply", np.full((4, 3), np.nan)), "points.ply",
                          "non-finite"),
    "scene.json not JSON": (lambda r: (r / "scene.json").write_text("{broken"), "scene.json", "not valid JSON"),
    "scene.json a list": (lambda r: (r / "scene.json").write_text("[1, 2]"), "scene.json", "JSON object"),
    "scene.json binary": (lambda r: (r / "scene.json").write_bytes(b"\xff\xfe\x00"), "scene.json", "cannot read"),
    "sfm garbage": (lambda r: (r / "sfm" / "00000001.npy").write_bytes(b"junk"), "00000001.npy", "SfM points"),
    "sfm wrong shape": (lambda r: np.save(r / "sfm" / "00000002.npy", np.ones((4, 2))), "00000002.npy", "(M, 3)"),
    "sfm negative depth": (lambda r: np.save(r / "sfm" / "00000000.npy", -np.ones((4, 3))), "00000000.npy",
                           "depths ≤ 0"),
}


def test_scene_with_gt_files_passes_and_reports_them(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = _with_gt(write_plane_scene(tmp_path / "scene"))
    assert main(["check", str(root)]) == 0
    out = capsys.readouterr().out
    assert "gt/mesh.ply: yes" in out and "gt/points.ply: yes" in out and "scene.json: yes" in out
    assert "sfm/ points: 3/3 views" in out


@pytest.mark.parametrize("name", list(BREAKAGES))
def test_broken_scene_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    root = _with_gt(write_plane_scene(tmp_path / "scene"))
    breakage, file_name, text = BREAKAGES[name]
    breakage(root)
    assert_check_refuses(capsys, main(["check", str(root)]), file_name, text)


def test_check_and_infer_agree_on_a_view_without_sources(tmp_path: Path) -> None:
    """The dataset ``infer`` and ``train`` build raises the very line ``check`` prints."""
    from ramvsnet.data.dataset import DatasetConfig, MVSDataset
    from ramvsnet.data.scene_folder import load_scene_folder
    from ramvsnet.errors import InputError

    root = write_plane_scene(tmp_path / "scene")
    (root / "pair.txt").write_text("3\n0\n0\n1\n1 0 1.0\n2\n1 0 1.0\n")
    with pytest.raises(InputError) as dataset_error:
        MVSDataset([load_scene_folder(root)], DatasetConfig(num_views=2))
    from ramvsnet.cli.check_command import check_sources

    with pytest.raises(InputError) as check_error:
        check_sources(load_scene_folder(root))
    assert str(check_error.value) == str(dataset_error.value)
