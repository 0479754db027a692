from pathlib import Path

import numpy as np
import pytest

from ramvsnet.errors import InputError
from ramvsnet.io.cam_file import DEFAULT_DEPTH_NUM, CamFile, read_cam_file, write_cam_file


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _cam(depth_num: int | None = None, depth_max: float | None = None) -> CamFile:
    extrinsic = np.eye(4)
    extrinsic[:3, :3] = _rotation(1)
    extrinsic[:3, 3] = [12.3456789, -7.25, 501.125]
    intrinsic = np.array([[361.54125, 0.1, 82.900625], [0.0, 360.3975, 66.383875], [0.0, 0.0, 1.0]])
    return CamFile(extrinsic, intrinsic, 425.0, 2.5, depth_num, depth_max)


@pytest.mark.parametrize(("depth_num", "depth_max", "end"), [
    (None, None, 425.0 + 2.5 * (DEFAULT_DEPTH_NUM - 1)),
    (48, None, 425.0 + 2.5 * 47),
    (192, 935.0, 935.0),
])
def test_round_trip_every_depth_line(tmp_path: Path, depth_num, depth_max, end) -> None:
    cam = _cam(depth_num, depth_max)
    path = tmp_path / "00000000_cam.txt"
    write_cam_file(path, cam)
    back = read_cam_file(path)
    np.testing.assert_array_equal(back.extrinsic, cam.extrinsic)
    np.testing.assert_array_equal(back.intrinsic, cam.intrinsic)
    assert (back.depth_min, back.depth_interval, back.depth_num, back.depth_max) == (425.0, 2.5, depth_num,
                                                                                      depth_max)
    assert back.depth_range == (425.0, end)
    assert len(path.read_text().strip().splitlines()[-1].split()) == 2 + (depth_num is not None) + (
        depth_max is not None)


def test_reads_dtu_style_file_and_camera_centre(tmp_path: Path) -> None:
    path = tmp_path / "cam.txt"
    path.write_text("extrinsic\n1 0 0 -10\n0 1 0 5\n0 0 1 2\n0 0 0 1\n\nintrinsic\n100 0 40\n0 100 30\n0 0 1\n\n"
                    "425.0 2.5 192 900\n")
    cam = read_cam_file(path)
    np.testing.assert_allclose(cam.camera_center, [10, -5, -2])
    assert cam.depth_range == (425.0, 900.0)
    with pytest.raises(ValueError):
        cam.intrinsic[0, 0] = 1  # read-only


GOOD_EXT = ["1 0 0 0", "0 1 0 0", "0 0 1 0", "0 0 0 1"]
GOOD_INT = ["100 0 40", "0 100 30", "0 0 1"]


def _text(ext=None, intr=None, depth="425 2.5", ext_kw="extrinsic", int_kw="intrinsic") -> str:
    parts = [ext_kw, *(GOOD_EXT if ext is None else ext), "", int_kw, *(GOOD_INT if intr is None else intr), ""]
    if depth is not None:
        parts.append(depth)
    return "\n".join(parts) + "\n"


@pytest.mark.parametrize(("text", "field"), [
    (_text(ext_kw="extrinsics_typo"), "extrinsic"),
    (_text(int_kw="intr"), "intrinsic"),
    (_text(ext=GOOD_EXT[:3]), "extrinsic"),
    (_text(ext=["1 0 0 0", "0 1 0", "0 0 1 0", "0 0 0 1"]), "extrinsic"),
    (_text(ext=["1 0 0 x", *GOOD_EXT[1:]]), "extrinsic"),
    (_text(ext=["1 0 0 nan", *GOOD_EXT[1:]]), "extrinsic"),
    (_text(ext=[*GOOD_EXT[:3], "0 0 1 1"]), "extrinsic"),
    (_text(ext=["2 0 0 0", *GOOD_EXT[1:]]), "extrinsic"),
    (_text(intr=["100 0 40", "0 100 30"]), "intrinsic"),
    (_text(intr=["100 0 40", "0 100 inf", "0 0 1"]), "intrinsic"),
    (_text(intr=["100 0 40", "0 0 30", "0 0 1"]), "intrinsic"),
    (_text(intr=["100 0 40", "0 100 30", "0 1 1"]), "intrinsic"),
    (_text(depth=None), "DEPTH_MIN"),
    (_text(depth="425"), "DEPTH_MIN"),
    (_text(depth="425 2.5 192 900 1"), "DEPTH_MIN"),
    (_text(depth="abc 2.5"), "DEPTH_MIN"),
    (_text(depth="0 2.5"), "DEPTH_MIN"),
    (_text(depth="-5 2.5"), "DEPTH_MIN"),
    (_text(depth="425 0"), "DEPTH_INTERVAL"),
    (_text(depth="425 -1"), "DEPTH_INTERVAL"),
    (_text(depth="425 2.5 1.5"), "DEPTH_NUM"),
    (_text(depth="425 2.5 192 400"), "DEPTH_MAX"),
    (_text(depth="425 2.5 192 425"), "DEPTH_MAX"),
    (_text(depth="425 2.5 192 inf"), "DEPTH_MAX"),
    # overflow and absurd magnitudes (float32 would turn them into inf downstream)
    (_text(depth="528.76 1e308"), "DEPTH_INTERVAL"),
    (_text(depth="1.76e300 2.5"), "DEPTH_MIN"),
    (_text(depth="425 1e400"), "DEPTH_INTERVAL"),
    (_text(depth="425 2.5 192 1.76e300"), "DEPTH_MAX"),
    (_text(depth="425 2.5 1e300"), "DEPTH_NUM"),
    (_text(depth="425 1e10 1000000"), "DEPTH_NUM"),
    (_text(depth="425 1e11"), "DEPTH_INTERVAL"),
    (_text(depth="1.76e300"), "DEPTH_MIN"),
    (_text(ext=["1 0 0 1e300", *GOOD_EXT[1:]]), "extrinsic"),
    (_text(intr=["1e300 0 40", "0 1e300 30", "0 0 1"]), "intrinsic"),
])
def test_malformed_cam_files_name_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "00000003_cam.txt"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_cam_file(path)
    assert info.value.source == str(path)
    assert info.value.field == field
    assert str(path) in str(info.value) and field in str(info.value)


def test_missing_cam_file(tmp_path: Path) -> None:
    with pytest.raises(InputError) as info:
        read_cam_file(tmp_path / "nope_cam.txt")
    assert info.value.source.endswith("nope_cam.txt")


def test_utf8_bom_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "00000000_cam.txt"
    path.write_bytes(b"\xef\xbb\xbf" + _text().encode("utf-8"))
    cam = read_cam_file(path)
    assert cam.depth_min == 425.0 and cam.intrinsic[0, 0] == 100.0
