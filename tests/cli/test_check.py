import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.io.images import write_image
from ramvsnet.io.pfm import write_pfm
from tests.outputs import assert_check_refuses
from tests.scene_factory import write_plane_scene


def _replace_line(path: Path, old: str, new: str) -> None:
    path.write_text(path.read_text().replace(old, new, 1))


def _cam(root: Path) -> Path:
    return root / "cams" / "00000001_cam.txt"


BREAKAGES: dict[str, tuple[Callable[[Path], None], str, str]] = {
    # name: (how to break the scene, the file the message must name, text the message must contain)
    "no pair.txt": (lambda r: (r / "pair.txt").unlink(), "pair.txt", "missing"),
    "no cams folder": (lambda r: [p.unlink() for p in (r / "cams").iterdir()] and (r / "cams").rmdir(), "cams",
                       "missing"),
    "missing cam": (lambda r: _cam(r).unlink(), "00000001_cam.txt", "missing"),
    "extrinsic keyword": (lambda r: _replace_line(_cam(r), "extrinsic", "extrnsic"), "00000001_cam.txt",
                          "extrinsic"),
    "intrinsic numbers": (lambda r: _replace_line(_cam(r), "\n0.0 0.0 1.0\n\n", "\n0.0 1.0\n\n"), "00000001_cam.txt",
                          "intrinsic"),
    "reversed range": (lambda r: _cam(r).write_text(_cam(r).read_text().rsplit("\n", 2)[0]
                                                    + "\n700.0 2.0 64 600.0\n"), "00000001_cam.txt", "DEPTH_MAX"),
    "pair count": (lambda r: _replace_line(r / "pair.txt", "3\n", "4\n"), "pair.txt", "line 1"),
    "view missing from pair": (lambda r: write_image(r / "images" / "00000007.png",
                                                     np.zeros((64, 80, 3), np.uint8)), "pair.txt", "view 7"),
    "mixed sizes": (lambda r: write_image(r / "images" / "00000002.png", np.zeros((64, 96, 3), np.uint8)),
                    "00000002.png", "size"),
    "depth size": (lambda r: write_pfm(r / "depths" / "00000000.pfm", np.ones((8, 8), np.float32)),
                   "00000000.pfm", "size"),
    "truncated image": (lambda r: (r / "images" / "00000001.png").write_bytes(b"\x89PNG"), "00000001.png",
                        "image"),
    # the header survives, the data does not: only a full read catches these
    "image cut in half": (lambda r: _truncate(r / "images" / "00000001.png"), "00000001.png", "image"),
    "GT depth cut in half": (lambda r: _truncate(r / "depths" / "00000002.pfm"), "00000002.pfm", "data"),
    "depth line overflows": (lambda r: _cam(r).write_text(_cam(r).read_text().rsplit("\n", 2)[0]
                                                          + "\n528.76 1e308\n"), "00000001_cam.txt",
                             "DEPTH_INTERVAL"),
    "absurd depth": (lambda r: _cam(r).write_text(_cam(r).read_text().rsplit("\n", 2)[0] + "\n1.76e300 2.5\n"),
                     "00000001_cam.txt", "DEPTH_MIN"),
    "source listed twice": (lambda r: (r / "pair.txt").write_text("3\n0\n2 1 1.0 1 0.5\n1\n1 0 1.0\n2\n1 0 1.0\n"),
                            "pair.txt", "listed twice"),
}


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])


def test_good_scene_summary(plane_scene: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(plane_scene)]) == 0
    out = capsys.readouterr().out
    assert "views: 3" in out and "64×80" in out and "480 .. 720" in out and "GT depth: 3/3" in out
    assert "region masks: 0/3" in out and "scene.json: yes" in out


@pytest.mark.parametrize("name", list(BREAKAGES))
def test_bad_scene_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    root = write_plane_scene(tmp_path / "scene")
    breakage, file_name, text = BREAKAGES[name]
    breakage(root)
    assert_check_refuses(capsys, main(["check", str(root)]), file_name, text)


def test_cam_file_with_bom_is_accepted(plane_scene: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _cam(plane_scene).write_bytes(b"\xef\xbb\xbf" + _cam(plane_scene).read_bytes())
    assert main(["check", str(plane_scene)]) == 0
    assert "views: 3" in capsys.readouterr().out


def test_subprocess_bad_scene(tmp_path: Path) -> None:
    root = write_plane_scene(tmp_path / "scene")
    _replace_line(_cam(root), "intrinsic", "intrinsics")
    result = subprocess.run([sys.executable, "-m", "ramvsnet", "check", str(root)], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "Traceback" not in result.stderr
    assert "00000001_cam.txt: intrinsic:" in result.stderr


def test_help_lists_check() -> None:
    with pytest.raises(SystemExit) as info:
        main(["check", "--help"])
    assert info.value.code == 0
