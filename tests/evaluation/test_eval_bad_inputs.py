"""``ramvsnet eval`` on inputs it cannot score: a corrupt or face-less mesh PLY (in the run or the GT scene), a crop
volume that keeps nothing, RUN/metrics.json that is a folder; and ``--ground-plane`` with negative numbers in
scientific notation. Each refusal is one line naming the file (and field), exit 2, no traceback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from ramvsnet.cli import build_parser, main
from ramvsnet.errors import InputError
from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene


@pytest.fixture
def run_and_scene(tmp_path: Path) -> tuple[Path, Path]:
    """A fused 4-view 32×40 sphere run and its GT scene (gt/points.ply, gt/mesh.ply)."""
    rig = make_rig(4, 32, 40)
    scene = write_sphere_scene(tmp_path / "scene", rig)
    run = write_run(tmp_path / "run", rig, scene=str(scene))
    assert main(["fuse", str(run), "--min-views", "2", "--quiet"]) == 0
    return run, scene


def _eval_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The one error line of ``ramvsnet eval ARGV`` (exit 2, no traceback)."""
    capsys.readouterr()
    assert main(["eval", *argv]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line.startswith("ramvsnet eval: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("name", ["mesh", "mesh_tsdf"])
def test_truncated_run_mesh(run_and_scene: tuple[Path, Path], capsys: pytest.CaptureFixture[str], name: str) -> None:
    run, scene = run_and_scene
    (run / f"{name}.ply").write_bytes((scene / "gt" / "mesh.ply").read_bytes()[:1000])
    line = _eval_error([str(run)], capsys)
    assert line.startswith(f"ramvsnet eval: error: {run / f'{name}.ply'}: cannot read PLY"), line
    assert not (run / "metrics.json").exists()


def test_point_cloud_as_run_mesh(run_and_scene: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    run, _ = run_and_scene
    shutil.copyfile(run / "points.ply", run / "mesh.ply")
    line = _eval_error([str(run)], capsys)
    assert line.startswith(f"ramvsnet eval: error: {run / 'mesh.ply'}: has no faces"), line


@pytest.mark.parametrize("damage", ["truncated", "point cloud"])
def test_bad_gt_mesh(run_and_scene: tuple[Path, Path], capsys: pytest.CaptureFixture[str], damage: str) -> None:
    run, scene = run_and_scene
    shutil.copyfile(scene / "gt" / "mesh.ply", run / "mesh.ply")  # a good prediction: the GT side is at fault
    gt_mesh = scene / "gt" / "mesh.ply"
    if damage == "truncated":
        gt_mesh.write_bytes(gt_mesh.read_bytes()[:1000])
    else:
        shutil.copyfile(scene / "gt" / "points.ply", gt_mesh)
    line = _eval_error([str(run), "--gt", str(scene)], capsys)
    expected = "cannot read PLY" if damage == "truncated" else "has no faces"
    assert line.startswith(f"ramvsnet eval: error: {gt_mesh}: {expected}"), line


def test_good_meshes_are_scored(run_and_scene: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    run, scene = run_and_scene
    shutil.copyfile(scene / "gt" / "mesh.ply", run / "mesh.ply")
    capsys.readouterr()
    assert main(["eval", str(run)]) == 0
    assert json.loads(capsys.readouterr().out)["mesh"]["accuracy"] < 2.0  # the GT mesh itself: sampling only


def _crop(path: Path, **changes: object) -> Path:
    """A crop file around the whole sphere, with ``changes`` to its fields."""
    crop = {"class_name": "SelectionPolygonVolume", "version_major": 1, "version_minor": 0,
            "bounding_polygon": [[-500.0, -500.0, 0.0], [500.0, -500.0, 0.0], [500.0, 500.0, 0.0],
                                 [-500.0, 500.0, 0.0]],
            "orthogonal_axis": "Z", "axis_min": -500.0, "axis_max": 500.0}
    path.write_text(json.dumps({**crop, **changes}))
    return path


DEGENERATE_CROPS: dict[str, tuple[dict[str, object], str]] = {
    "axis_min above axis_max": ({"axis_min": 5.0, "axis_max": 3.0}, "axis_min"),
    "axis_min equal to axis_max": ({"axis_min": 3.0, "axis_max": 3.0}, "axis_min"),
    "infinite axis_max": ({"axis_max": float("inf")}, "axis_max"),
    "two points": ({"bounding_polygon": [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]}, "bounding_polygon"),
    "no points": ({"bounding_polygon": []}, "bounding_polygon"),
    "2-D points": ({"bounding_polygon": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]}, "bounding_polygon"),
    "points on a line": ({"bounding_polygon": [[0.0, 0.0, 0.0], [1.0, 1.0, 7.0], [3.0, 3.0, -2.0]]},
                         "bounding_polygon"),
}


@pytest.mark.parametrize("name", list(DEGENERATE_CROPS))
def test_degenerate_crop_is_refused(tmp_path: Path, name: str) -> None:
    from ramvsnet.evaluation.point_metrics import read_crop_volume

    changes, field = DEGENERATE_CROPS[name]
    path = _crop(tmp_path / "crop.json", **changes)
    with pytest.raises(InputError) as caught:
        read_crop_volume(path)
    assert (caught.value.source, caught.value.field) == (str(path), field)


def test_crop_on_a_line_across_its_axis_is_refused_but_not_along_it(tmp_path: Path) -> None:
    """Only the coordinates across orthogonal_axis matter: a triangle seen along z is fine whatever its z."""
    from ramvsnet.evaluation.point_metrics import read_crop_volume

    polygon = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    assert read_crop_volume(_crop(tmp_path / "z.json", bounding_polygon=polygon)).axis == 2
    with pytest.raises(InputError, match="bounding_polygon"):
        read_crop_volume(_crop(tmp_path / "y.json", bounding_polygon=polygon, orthogonal_axis="Y"))


def test_degenerate_crop_on_the_command_line(run_and_scene: tuple[Path, Path], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    run, _ = run_and_scene
    crop = _crop(tmp_path / "crop.json", axis_min=5.0, axis_max=3.0)
    line = _eval_error([str(run), "--crop", str(crop)], capsys)
    assert line.startswith(f"ramvsnet eval: error: {crop}: axis_min: "), line
    assert not (run / "metrics.json").exists()
    capsys.readouterr()
    assert main(["eval", str(run)]) == 0
    uncropped = json.loads(capsys.readouterr().out)["points_tanks"]
    assert main(["eval", str(run), "--crop", str(_crop(tmp_path / "good.json"))]) == 0
    assert json.loads(capsys.readouterr().out)["points_tanks"] == uncropped  # a crop around everything


def test_metrics_json_that_is_a_folder(run_and_scene: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    run, _ = run_and_scene
    (run / "metrics.json").mkdir()
    line = _eval_error([str(run)], capsys)
    assert line.startswith(f"ramvsnet eval: error: {run / 'metrics.json'}: is a folder"), line
    assert (run / "metrics.json").is_dir()


@pytest.mark.parametrize("tokens, values", [
    (["0", "0", "1", "-6.4e2"], [0.0, 0.0, 1.0, -640.0]),
    (["-1E-3", "-.5", "-2.", "-7"], [-0.001, -0.5, -2.0, -7.0]),
    (["1e+2", "-0", "0", "-1e2"], [100.0, -0.0, 0.0, -100.0]),
])
def test_ground_plane_takes_negative_numbers_in_scientific_notation(tokens: list[str], values: list[float]) -> None:
    args = build_parser("eval").parse_args(["eval", "run", "--ground-plane", *tokens, "--tau", "2"])
    assert args.ground_plane == values and args.tau == 2.0


def test_ground_plane_is_used(run_and_scene: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """A plane below everything (z > −6.4e2) keeps the GT: the same DTU metrics as without it."""
    run, _ = run_and_scene
    capsys.readouterr()
    assert main(["eval", str(run)]) == 0
    plain = json.loads(capsys.readouterr().out)["points_dtu"]
    assert main(["eval", str(run), "--ground-plane", "0", "0", "1", "6.4e2"]) == 0
    assert json.loads(capsys.readouterr().out)["points_dtu"] == plain
