"""A damaged copy of the demo scene: reported without ``--overwrite`` (one line naming the file, exit 2), restored
with it (every file back to its digest in manifest.sha256); ``ramvsnet demo`` repairs its own copy."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.io.digest import sha256_of
from ramvsnet.samples import write_demo_scene
from ramvsnet.samples.demo import MANIFEST_NAME, damaged_file


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_demo_scene(tmp_path_factory.mktemp("demo") / "demo")


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): sha256_of(p) for p in sorted(folder.rglob("*")) if p.is_file()}


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _append(path: Path) -> None:
    path.write_bytes(path.read_bytes() + b"junk")


# name: (the damaged file, relative to the scene; what is done to it)
DAMAGE: dict[str, tuple[str, Callable[[Path], None]]] = {
    "truncated image": ("images/00000003.png", _truncate),
    "bytes appended to an image": ("images/00000000.png", _append),
    "edited cam file": ("cams/00000002_cam.txt", lambda p: p.write_text(p.read_text().replace("1", "2", 1))),
    "deleted GT depth": ("depths/00000004.pfm", lambda p: p.unlink()),
    "truncated GT points": ("gt/points.ply", _truncate),
    "deleted manifest": (MANIFEST_NAME, lambda p: p.unlink()),
}


def test_intact_copy_verifies(demo: Path) -> None:
    assert damaged_file(demo) is None
    listed = {line.split("  ", 1)[1] for line in (demo / MANIFEST_NAME).read_text().splitlines()}
    assert listed == set(_digests(demo)) - {MANIFEST_NAME}  # every file but the manifest itself


@pytest.mark.parametrize("name", list(DAMAGE))
def test_damaged_copy_is_reported_then_restored_by_overwrite(demo: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str], name: str) -> None:
    relative, damage = DAMAGE[name]
    copy = tmp_path / "demo"
    shutil.copytree(demo, copy)
    damage(copy / relative)
    capsys.readouterr()
    assert main(["sample", "demo", str(copy)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ramvsnet sample: error: {copy / relative}: "), lines
    assert "--overwrite" in lines[0]
    assert main(["sample", "demo", str(copy), "--overwrite"]) == 0
    assert _digests(copy) == _digests(demo) and damaged_file(copy) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"]  # no staging folder left


def test_repair_restores_a_damaged_copy_but_no_other_scene(demo: Path, tmp_path: Path) -> None:
    copy = tmp_path / "demo"
    shutil.copytree(demo, copy)
    _truncate(copy / "images" / "00000001.png")
    assert write_demo_scene(copy, repair=True) == copy and _digests(copy) == _digests(demo)
    other = tmp_path / "other"
    (other / "images").mkdir(parents=True)
    (other / "pair.txt").write_text("0\n")
    with pytest.raises(InputError, match="already holds a scene"):
        write_demo_scene(other, repair=True)
