"""MVSNet camera files (``cams/00000000_cam.txt``).

Layout (blank lines optional, keywords case-insensitive)::

    extrinsic
    r11 r12 r13 t1
    r21 r22 r23 t2
    r31 r32 r33 t3
    0 0 0 1

    intrinsic
    fx s cx
    0 fy cy
    0 0 1

    DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM [DEPTH_MAX]]

The extrinsic is world→camera, in scene units (DTU: millimetres). The intrinsic is for the image as stored
next to the file (OpenCV pixel convention, docs/ARCHITECTURE.md). The depth line gives the reference depth
range of the view: either ``DEPTH_MIN DEPTH_INTERVAL`` (DTU test), optionally with ``DEPTH_NUM`` and
``DEPTH_MAX`` (Tanks and Temples, BlendedMVS). When ``DEPTH_MAX`` is absent the range ends at
``DEPTH_MIN + DEPTH_INTERVAL · (DEPTH_NUM − 1)``, with ``DEPTH_NUM`` = 192 when absent too (DTU's convention:
192 planes every 2.5 mm from 425 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path

__all__ = ["DEFAULT_DEPTH_NUM", "CamFile", "check_extrinsic", "check_intrinsic", "read_cam_file", "write_cam_file"]

#: Number of depth planes assumed when a cam file gives only DEPTH_MIN and DEPTH_INTERVAL (DTU).
DEFAULT_DEPTH_NUM = 192

_DEPTH_LINE = "DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX]"

#: Largest magnitude accepted for any number of a cam file, and for the depth range it implies (scene units).
#: Far beyond any real scene, far below float32 overflow (3.4e38), so nothing read here turns into inf later.
MAX_MAGNITUDE = 1e12

#: Largest DEPTH_NUM accepted (a plane count, not a memory size: the file only uses it for the range).
MAX_DEPTH_NUM = 1_000_000


@dataclass(frozen=True, eq=False)
class CamFile:
    """The contents of one cam file.

    Attributes:
        extrinsic: (4, 4) float64 world→camera ``[[R, t], [0, 0, 0, 1]]``, scene units. Read-only array.
        intrinsic: (3, 3) float64 pixel intrinsics of the stored image. Read-only array.
        depth_min: nearest depth of the view's range, scene units (> 0).
        depth_interval: spacing of the file's depth planes, scene units (> 0).
        depth_num: number of planes, when the file gives it.
        depth_max: farthest depth, when the file gives it (> depth_min).
    """

    extrinsic: np.ndarray
    intrinsic: np.ndarray
    depth_min: float
    depth_interval: float
    depth_num: int | None = None
    depth_max: float | None = None

    def __post_init__(self) -> None:
        extrinsic = np.array(self.extrinsic, dtype=np.float64)
        intrinsic = np.array(self.intrinsic, dtype=np.float64)
        if extrinsic.shape != (4, 4) or intrinsic.shape != (3, 3):
            raise ValueError(f"CamFile needs a (4, 4) extrinsic and a (3, 3) intrinsic, got "
                             f"{extrinsic.shape} and {intrinsic.shape}")
        extrinsic.setflags(write=False)
        intrinsic.setflags(write=False)
        object.__setattr__(self, "extrinsic", extrinsic)
        object.__setattr__(self, "intrinsic", intrinsic)
        object.__setattr__(self, "depth_min", float(self.depth_min))
        object.__setattr__(self, "depth_interval", float(self.depth_interval))
        if self.depth_num is not None:
            object.__setattr__(self, "depth_num", int(self.depth_num))
        if self.depth_max is not None:
            object.__setattr__(self, "depth_max", float(self.depth_max))

    @property
    def depth_end(self) -> float:
        """Farthest depth: DEPTH_MAX if given, else DEPTH_MIN + DEPTH_INTERVAL · (DEPTH_NUM − 1)."""
        if self.depth_max is not None:
            return self.depth_max
        num = self.depth_num if self.depth_num is not None else DEFAULT_DEPTH_NUM
        return self.depth_min + self.depth_interval * (num - 1)

    @property
    def depth_range(self) -> tuple[float, float]:
        """(nearest, farthest) depth of the view, scene units."""
        return self.depth_min, self.depth_end

    @property
    def camera_center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates, ``−Rᵀ t``."""
        rot = self.extrinsic[:3, :3]
        return -rot.T @ self.extrinsic[:3, 3]


def _numbers(path: Path, field: str, tokens: list[str]) -> np.ndarray:
    values = []
    for token in tokens:
        try:
            values.append(float(token))
        except ValueError:
            raise InputError(path, field, f"not a number: {token!r}") from None
    return np.array(values, dtype=np.float64)


def _find_keyword(path: Path, lines: list[str], keyword: str, start: int) -> int:
    for index in range(start, len(lines)):
        if lines[index].lower() == keyword:
            return index
    raise InputError(path, keyword, f"missing the '{keyword}' keyword line")


def _matrix(path: Path, field: str, lines: list[str], rows: int) -> np.ndarray:
    tokens = [token for line in lines for token in line.split()]
    if len(lines) != rows or len(tokens) != rows * rows:
        raise InputError(path, field, f"expected {rows} rows of {rows} numbers, got {len(lines)} rows with "
                                      f"{len(tokens)} numbers")
    values = _numbers(path, field, tokens)
    if not np.all(np.isfinite(values)):
        raise InputError(path, field, "contains NaN or infinite values")
    if np.abs(values).max() > MAX_MAGNITUDE:
        raise InputError(path, field, f"contains an absurd value {np.abs(values).max():g} (limit "
                                      f"{MAX_MAGNITUDE:g})")
    return values.reshape(rows, rows)


def check_extrinsic(path: str | Path, extrinsic: np.ndarray) -> None:
    """Refuse a (4, 4) world-to-camera matrix whose last row is not ``0 0 0 1`` or whose R is not a rotation
    (InputError naming ``path``, field ``extrinsic``)."""
    if not np.allclose(extrinsic[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        got = " ".join(f"{x:g}" for x in extrinsic[3])
        raise InputError(path, "extrinsic", f"last row must be '0 0 0 1', got '{got}'")
    rot = extrinsic[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-2) or np.linalg.det(rot) <= 0:
        raise InputError(path, "extrinsic", "the 3×3 rotation part is not a rotation (orthonormal, det +1)")


def check_intrinsic(path: str | Path, intrinsic: np.ndarray) -> None:
    """Refuse a (3, 3) K whose last row is not ``0 0 1``, that is singular, or whose focal lengths are not positive
    (InputError naming ``path``, field ``intrinsic``)."""
    if not np.allclose(intrinsic[2], [0.0, 0.0, 1.0], atol=1e-6):
        got = " ".join(f"{x:g}" for x in intrinsic[2])
        raise InputError(path, "intrinsic", f"last row must be '0 0 1', got '{got}'")
    scale = max(float(np.abs(intrinsic[:2, :2]).max()), 1e-300)
    if abs(float(np.linalg.det(intrinsic))) <= 1e-9 * scale * scale:
        raise InputError(path, "intrinsic", "matrix is singular (focal length zero?)")
    if intrinsic[0, 0] <= 0 or intrinsic[1, 1] <= 0:
        raise InputError(path, "intrinsic", f"focal lengths must be > 0, got fx {intrinsic[0, 0]:g} and fy "
                                            f"{intrinsic[1, 1]:g}")


def _depth_line(path: Path, lines: list[str]) -> tuple[float, float, int | None, float | None]:
    if not lines:
        raise InputError(path, "DEPTH_MIN", f"missing the depth line '{_DEPTH_LINE}'")
    if len(lines) > 1:
        raise InputError(path, "DEPTH_MIN", f"expected one depth line after the intrinsic, got {len(lines)}")
    tokens = lines[0].split()
    names = ("DEPTH_MIN", "DEPTH_INTERVAL", "DEPTH_NUM", "DEPTH_MAX")
    if not 2 <= len(tokens) <= 4:
        raise InputError(path, "DEPTH_MIN", f"the depth line '{_DEPTH_LINE}' needs 2 to 4 numbers, "
                                            f"got {len(tokens)}")
    values = [float(_numbers(path, name, [token])[0]) for name, token in zip(names, tokens)]
    for name, value in zip(names, values):
        if not math.isfinite(value):
            raise InputError(path, name, f"must be finite, got {value}")
        if name != "DEPTH_NUM" and abs(value) > MAX_MAGNITUDE:
            raise InputError(path, name, f"absurd value {value:g} (limit {MAX_MAGNITUDE:g} scene units)")
    depth_min, interval = values[0], values[1]
    if depth_min <= 0:
        raise InputError(path, "DEPTH_MIN", f"must be > 0, got {depth_min:g}")
    if interval <= 0:
        raise InputError(path, "DEPTH_INTERVAL", f"must be > 0, got {interval:g}")
    depth_num = None
    if len(values) >= 3:
        if values[2] != int(values[2]) or not 2 <= values[2] <= MAX_DEPTH_NUM:
            raise InputError(path, "DEPTH_NUM", f"must be an integer in 2..{MAX_DEPTH_NUM}, got {tokens[2]}")
        depth_num = int(values[2])
    depth_max = None
    if len(values) == 4:
        depth_max = values[3]
        if depth_max <= depth_min:
            raise InputError(path, "DEPTH_MAX", f"must be greater than DEPTH_MIN ({depth_min:g}), got "
                                                f"{depth_max:g} (reversed or empty range)")
    else:
        depth_end = depth_min + interval * ((depth_num or DEFAULT_DEPTH_NUM) - 1)
        if depth_end > MAX_MAGNITUDE:
            field = "DEPTH_INTERVAL" if depth_num is None else "DEPTH_NUM"
            raise InputError(path, field, f"the implied farthest depth DEPTH_MIN + DEPTH_INTERVAL·(DEPTH_NUM − 1) "
                                          f"= {depth_end:g} is absurd (limit {MAX_MAGNITUDE:g} scene units)")
    return depth_min, interval, depth_num, depth_max


def read_cam_file(path: str | Path) -> CamFile:
    """Read and validate one cam file.

    Args:
        path: the ``*_cam.txt`` file.

    Returns:
        The :class:`CamFile`.

    Raises:
        InputError: naming the file and the field ("extrinsic", "intrinsic", "DEPTH_MIN", "DEPTH_INTERVAL",
            "DEPTH_NUM", "DEPTH_MAX") for any malformed content; an empty field if the file is unreadable.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")  # -sig: a leading BOM is dropped
    except OSError as error:
        raise InputError(path, "", f"cannot read cam file ({error.strerror or error})") from None
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    ext_at = _find_keyword(path, lines, "extrinsic", 0)
    int_at = _find_keyword(path, lines, "intrinsic", ext_at + 1)
    extrinsic = _matrix(path, "extrinsic", lines[ext_at + 1:int_at], 4)
    check_extrinsic(path, extrinsic)
    intrinsic = _matrix(path, "intrinsic", lines[int_at + 1:int_at + 4], 3)
    check_intrinsic(path, intrinsic)
    depth_min, interval, depth_num, depth_max = _depth_line(path, lines[int_at + 4:])
    return CamFile(extrinsic, intrinsic, depth_min, interval, depth_num, depth_max)


def _format_row(row: np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in row)


def write_cam_file(path: str | Path, cam: CamFile) -> None:
    """Write ``cam`` atomically in the layout above, with full float precision.

    The depth line has 2 numbers when neither ``depth_num`` nor ``depth_max`` is set, 3 with ``depth_num``
    only, and 4 with ``depth_max`` (``depth_num`` then defaults to round(range / interval) + 1).
    """
    lines = ["extrinsic", *(_format_row(r) for r in cam.extrinsic), "", "intrinsic",
             *(_format_row(r) for r in cam.intrinsic), ""]
    depth = [repr(cam.depth_min), repr(cam.depth_interval)]
    if cam.depth_max is not None:
        num = cam.depth_num
        if num is None:
            num = int(round((cam.depth_max - cam.depth_min) / cam.depth_interval)) + 1
        depth += [str(num), repr(cam.depth_max)]
    elif cam.depth_num is not None:
        depth.append(str(cam.depth_num))
    lines.append(" ".join(depth))
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
