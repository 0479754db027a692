"""``ramvsnet import``'s guards on its inputs and outputs: a COLMAP project (or any folder holding the import's
inputs) is never replaced, observations of points missing from points3D, ``--depth-num``'s bound, cascade-stereo
checkpoints with NaN weights and an existing weights file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.importers.cascade_stereo import import_cascade_stereo
from ramvsnet.importers.colmap_export import ColmapScene, export_colmap
from ramvsnet.io.cam_file import MAX_DEPTH_NUM, read_cam_file
from ramvsnet.models.weights import load_model
from tests.outputs import folder_snapshot, one_error_line
from tests.scene_factory import write_plane_scene

CHECKPOINT = Path(__file__).resolve().parents[1] / "fixtures" / "cascade_stereo" / "casmvsnet_random.ckpt"


@pytest.fixture(scope="module")
def colmap(tmp_path_factory: pytest.TempPathFactory) -> ColmapScene:
    """A text COLMAP model (and its images) of a 3-view 64×80 plane scene."""
    root = tmp_path_factory.mktemp("colmap")
    scene = write_plane_scene(root / "scene", num_views=3, height=64, width=80)
    return export_colmap(scene, root / "colmap", text=True, points_per_view=200)


def _import(model: Path, images: Path, out: Path, *extra: str) -> int:
    return main(["import", "colmap", str(model), "--images", str(images), "--out", str(out), "--quiet", *extra])


def _project(colmap: ColmapScene, root: Path) -> Path:
    """A COLMAP project folder: images/, sparse/0/ with the model, database.db."""
    project = root / "proj"
    shutil.copytree(colmap.images, project / "images")
    shutil.copytree(colmap.model, project / "sparse" / "0")
    (project / "database.db").write_bytes(b"SQLite format 3\x00")
    return project


def test_a_colmap_project_is_never_replaced(colmap: ColmapScene, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    project = _project(colmap, tmp_path)
    before = folder_snapshot(project)
    for extra in ((), ("--overwrite",)):
        assert _import(project / "sparse" / "0", project / "images", project, *extra) == 2
        line = one_error_line(capsys)
        assert f"error: {project}: contains the COLMAP model folder" in line and "--overwrite" not in line
    assert _import(project / "sparse" / "0", project / "images", project / "images", "--overwrite") == 2
    assert f"{project / 'images'}: is the COLMAP images folder" in one_error_line(capsys)
    assert folder_snapshot(project) == before


def test_a_folder_that_merely_has_images_is_not_a_scene(colmap: ColmapScene, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other"
    shutil.copytree(colmap.images, other / "images")
    (other / "notes.txt").write_text("keep\n")
    before = folder_snapshot(other)
    assert _import(colmap.model, colmap.images, other, "--overwrite") == 2
    line = one_error_line(capsys)
    assert f"{other}: is not empty and is not a scene folder" in line and "--overwrite" not in line
    assert folder_snapshot(other) == before


def test_a_scene_folder_is_replaced_with_overwrite(colmap: ColmapScene, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "scene"
    assert _import(colmap.model, colmap.images, out, "--depth-num", "16") == 0
    capsys.readouterr()
    assert _import(colmap.model, colmap.images, out) == 2
    assert "already holds a scene (use --overwrite to replace it)" in one_error_line(capsys)
    assert _import(colmap.model, colmap.images, out, "--overwrite") == 0
    assert read_cam_file(out / "cams" / "00000000_cam.txt").depth_num == 192


def _points3d_keeping(colmap: ColmapScene, root: Path, keep: slice) -> Path:
    """A copy of the model whose points3D.txt keeps the point lines ``keep`` (its header always)."""
    model = shutil.copytree(colmap.model, root / "model")
    lines = (colmap.model / "points3D.txt").read_text().splitlines()
    header = [line for line in lines if line.startswith("#")]
    body = [line for line in lines if not line.startswith("#")]
    (model / "points3D.txt").write_text("\n".join(header + body[keep]) + "\n")
    return model


def test_a_points3d_without_the_observed_points_is_one_line(colmap: ColmapScene, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    model = _points3d_keeping(colmap, tmp_path, slice(0, 0))  # header only, as in known-pose workflows
    out = tmp_path / "out"
    assert _import(model, colmap.images, out) == 2
    line = one_error_line(capsys)
    assert f"{model / 'points3D.txt'}: image " in line and "holds none of the" in line and "depth range" in line
    assert "KeyError" not in line and not out.exists()


def test_observations_of_missing_points_are_ignored(colmap: ColmapScene, tmp_path: Path) -> None:
    full, partial = tmp_path / "full", tmp_path / "partial"
    assert _import(colmap.model, colmap.images, full) == 0
    model = _points3d_keeping(colmap, tmp_path, slice(None, None, 2))
    assert _import(model, colmap.images, partial) == 0
    load_scene_folder(partial)
    for view in range(3):
        every = np.load(full / "sfm" / f"{view:08d}.npy")
        kept = np.load(partial / "sfm" / f"{view:08d}.npy")
        assert 0 < len(kept) < len(every)
        assert {tuple(row) for row in kept.tolist()} <= {tuple(row) for row in every.tolist()}


def test_depth_num_has_the_cam_readers_bound(colmap: ColmapScene, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert _import(colmap.model, colmap.images, out, "--depth-num", str(MAX_DEPTH_NUM + 1)) == 2
    line = one_error_line(capsys)
    assert line.startswith("ramvsnet import: error: --depth-num: ") and str(MAX_DEPTH_NUM) in line
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert _import(colmap.model, colmap.images, out, "--depth-num", str(MAX_DEPTH_NUM)) == 0
    assert load_scene_folder(out).views[0].cam.depth_num == MAX_DEPTH_NUM


def test_a_checkpoint_with_nan_weights_is_refused(tmp_path: Path) -> None:
    checkpoint = torch.load(CHECKPOINT, map_location="cpu", weights_only=True)
    key = "cost_regularization.1.conv7.conv.weight"
    checkpoint["model"][key].view(-1)[3] = float("nan")
    torch.save(checkpoint, tmp_path / "nan.ckpt")
    out = tmp_path / "w.safetensors"
    with pytest.raises(InputError) as caught:
        import_cascade_stereo(tmp_path / "nan.ckpt", out)
    message = str(caught.value)
    assert message.startswith(f"{tmp_path / 'nan.ckpt'}: model.{key}: holds 1 NaN or infinite values")
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_an_existing_weights_file_needs_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "w.safetensors"
    command = ["import", "cascade-stereo", str(CHECKPOINT), "--out", str(out)]
    assert main(command) == 0
    written = out.read_bytes()
    capsys.readouterr()
    assert main(command) == 2
    assert one_error_line(capsys) == f"ramvsnet import: error: {out}: already exists; pass --overwrite to replace it"
    assert out.read_bytes() == written
    assert main([*command, "--overwrite"]) == 0
    load_model(out)
    foreign = tmp_path / "foreign.safetensors"
    foreign.write_bytes(b"someone else's file")
    with pytest.raises(InputError, match="is not a ramvsnet weights file or card"):
        import_cascade_stereo(CHECKPOINT, foreign, overwrite=True)
    assert foreign.read_bytes() == b"someone else's file"
    card = tmp_path / "lone.json"
    card.write_text("{}\n")  # a card without its weights file: still not overwritten silently
    with pytest.raises(InputError, match="lone.json: already exists"):
        import_cascade_stereo(CHECKPOINT, tmp_path / "lone.safetensors")


def test_import_help_documents_overwrite(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["import", "cascade-stereo", "--help"])
    assert "--overwrite" in capsys.readouterr().out
