"""Impossible numeric options and option files of ``mesh``, ``fuse`` and ``eval``: exit 2, one line naming the
option (or the file and its field), before any work, nothing written; and no NaN ever reaches metrics.json."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene


@pytest.fixture(scope="module")
def sphere(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(run with volumes and points.ply, its GT scene)."""
    root = tmp_path_factory.mktemp("sphere")
    rig = make_rig(4, 32, 40)
    scene = write_sphere_scene(root / "scene", rig)
    run = write_run(root / "run", rig, volumes=True, scene=str(scene))
    assert main(["fuse", str(run), "--min-views", "2", "--quiet"]) == 0
    return run, scene


def _npz(path: Path, **arrays: np.ndarray) -> Path:
    np.savez(path, **arrays)
    return path


def _text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


GOOD_MASK = {"mask": np.ones((4, 4, 4), bool), "origin": np.zeros(3), "resolution": np.array(50.0)}
EYE = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"

# name: (extra arguments, built in the test's tmp folder; the text the one error line must contain)
CASES: dict[str, tuple[Callable[[Path], list[str]], str]] = {
    "mesh --voxel nan": (lambda t: ["mesh", "--voxel", "nan"], "--voxel"),
    "mesh --voxel -1": (lambda t: ["mesh", "--voxel", "-1"], "--voxel"),
    "mesh --voxel 0": (lambda t: ["mesh", "--voxel", "0"], "--voxel"),
    "mesh --voxel inf": (lambda t: ["mesh", "--voxel", "inf"], "--voxel"),
    "mesh --max-voxels 0": (lambda t: ["mesh", "--max-voxels", "0"], "--max-voxels"),
    "mesh --max-voxels TiB": (lambda t: ["mesh", "--max-voxels", str(10**13)], "GiB"),
    "fuse --rel-depth nan": (lambda t: ["fuse", "--rel-depth", "nan"], "--rel-depth"),
    "fuse --reproj nan": (lambda t: ["fuse", "--reproj", "nan"], "--reproj"),
    "fuse --reproj inf": (lambda t: ["fuse", "--reproj", "inf"], "--reproj"),
    "fuse --conf nan": (lambda t: ["fuse", "--conf", "nan"], "--conf"),
    "fuse --theta nan": (lambda t: ["fuse", "--theta", "nan"], "--theta"),
    "eval --tau -1": (lambda t: ["eval", "--tau", "-1"], "--tau"),
    "eval --tau nan": (lambda t: ["eval", "--tau", "nan"], "--tau"),
    "eval --max-dist -5": (lambda t: ["eval", "--max-dist", "-5"], "--max-dist"),
    "eval --downsample nan": (lambda t: ["eval", "--downsample", "nan"], "--downsample"),
    "eval --ground-plane nan": (lambda t: ["eval", "--ground-plane", "nan", "0", "1", "0"], "--ground-plane"),
    "eval --ground-plane zero normal": (lambda t: ["eval", "--ground-plane", "0", "0", "0", "1"],
                                        "--ground-plane"),
    "eval --alignment zeros": (lambda t: ["eval", "--alignment", str(_text(t / "a.txt", "0 " * 16))],
                               "a.txt: matrix: is all zero"),
    "eval --alignment singular": (lambda t: ["eval", "--alignment",
                                             str(_text(t / "a.txt", "0 0 0 0\n" * 3 + "0 0 0 1"))],
                                  "a.txt: matrix: the 3×3 part is singular"),
    "eval --alignment nan": (lambda t: ["eval", "--alignment",
                                        str(_text(t / "a.txt", EYE.replace("1 0 0 0", "nan 0 0 0", 1)))],
                             "a.txt: matrix: contains NaN"),
    "eval --alignment 3x3": (lambda t: ["eval", "--alignment", str(_text(t / "a.txt", "1 0 0\n0 1 0\n0 0 1\n"))],
                             "a.txt: expected a 4×4 matrix"),
    "eval --alignment words": (lambda t: ["eval", "--alignment", str(_text(t / "a.txt", "one two\n"))],
                               "a.txt: expected a 4×4 matrix"),
    "eval --alignment last row": (lambda t: ["eval", "--alignment",
                                             str(_text(t / "a.txt", EYE.replace("0 0 0 1", "0 0 1 1")))],
                                  "a.txt: row 4"),
    "eval --obs-mask 2-D mask": (lambda t: ["eval", "--obs-mask",
                                            str(_npz(t / "m.npz", **{**GOOD_MASK, "mask": np.ones((4, 4), bool)}))],
                                 "m.npz: mask:"),
    "eval --obs-mask origin (2,)": (lambda t: ["eval", "--obs-mask",
                                               str(_npz(t / "m.npz", **{**GOOD_MASK, "origin": np.zeros(2)}))],
                                    "m.npz: origin:"),
    "eval --obs-mask resolution (2,)": (lambda t: ["eval", "--obs-mask", str(_npz(
        t / "m.npz", **{**GOOD_MASK, "resolution": np.array([1.0, 2.0])}))], "m.npz: resolution:"),
    "eval --obs-mask resolution nan": (lambda t: ["eval", "--obs-mask", str(_npz(
        t / "m.npz", **{**GOOD_MASK, "resolution": np.array(np.nan)}))], "m.npz: resolution:"),
    "eval --obs-mask no origin": (lambda t: ["eval", "--obs-mask", str(_npz(
        t / "m.npz", mask=GOOD_MASK["mask"], resolution=GOOD_MASK["resolution"]))], "m.npz: origin: missing"),
    "eval --obs-mask not npz": (lambda t: ["eval", "--obs-mask", str(_text(t / "m.npz", "hello"))],
                                "m.npz: not an observability mask"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_hostile_option_is_one_line_exit_2_and_writes_nothing(sphere: tuple[Path, Path], tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str], name: str) -> None:
    run, _ = sphere
    build, text = CASES[name]
    command, *options = build(tmp_path)
    before = sorted(p.name for p in run.rglob("*"))
    capsys.readouterr()
    assert main([command, str(run), *options, *(["--quiet"] if command in ("mesh", "fuse") else [])]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"ramvsnet {command}: error: ") and text in lines[0], lines[0]
    assert captured.out == "" and sorted(p.name for p in run.rglob("*")) == before


def test_good_obs_mask_and_alignment_are_taken(sphere: tuple[Path, Path], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    run, _ = sphere
    mask = _npz(tmp_path / "m.npz", mask=np.ones((40, 40, 40), bool), origin=np.full(3, -1000.0),
                resolution=np.array(50.0))
    alignment = _text(tmp_path / "a.txt", EYE)
    assert main(["eval", str(run), "--obs-mask", str(mask), "--alignment", str(alignment)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["points_dtu"]["pred_points"] > 0 and out["points_tanks"]["precision"] > 0


def test_undefined_metrics_are_null_not_nan(sphere: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """A --max-dist so small that no point is within it: the means are undefined; metrics.json stays JSON."""
    run, _ = sphere
    assert main(["eval", str(run), "--max-dist", "1e-9"]) == 0
    captured = capsys.readouterr()
    text = (run / "metrics.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    metrics = json.loads(text)
    assert metrics["points_dtu"]["accuracy"] is None and metrics["points_dtu"]["overall"] is None
    assert "written as null" in captured.err and "points_dtu.accuracy" in captured.err
