"""Property-based fuzzing of the scene-file parsers (cam, pair, PFM): random bytes and random mutations of valid
files give either a valid result or :class:`InputError`, never another exception. ~50 examples each, seconds."""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ramvsnet.errors import InputError
from ramvsnet.io.cam_file import MAX_MAGNITUDE, read_cam_file
from ramvsnet.io.pair_file import read_pair_file
from ramvsnet.io.pfm import read_pfm, read_pfm_shape

FUZZ = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

VALID_CAM = (b"extrinsic\n1 0 0 -10\n0 1 0 5\n0 0 1 2\n0 0 0 1\n\nintrinsic\n100 0 40\n0 100 30\n0 0 1\n\n"
             b"425.0 2.5 192 900\n")
VALID_PAIR = b"3\n0\n2 1 10.5 2 3.0\n1\n2 0 10.5 2 1.0\n2\n1 0 3.0\n"
VALID_PFM = b"Pf\n4 3\n-1.0\n" + np.arange(12, dtype="<f4").tobytes()

# tokens a hostile or careless editor puts into text files
TOKENS = [b"nan", b"inf", b"-inf", b"1e308", b"1e400", b"-0", b"0", b"1", b"-1", b"x", b"\xef\xbb\xbf", b"\xff\xfe",
          b"\x00", b"\n", b"\r\n", b" ", b"\t", b"99999999999999999999", b"1_0", b"0x10", b"extrinsic", b"intrinsic",
          b"Pf", b"PF", b"-1.0", b"1.0"]


@st.composite
def mutated(draw: st.DrawFn, valid: bytes) -> bytes:
    """``valid`` with a few random edits: a byte flipped, a span deleted or duplicated, a token inserted, cut."""
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "delete", "duplicate", "insert", "truncate"]))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if kind == "flip" and data:
            data[at] = draw(st.integers(0, 255))
        elif kind == "delete":
            del data[at:at + draw(st.integers(1, 8))]
        elif kind == "duplicate":
            data[at:at] = data[at:at + draw(st.integers(1, 16))]
        elif kind == "insert":
            data[at:at] = draw(st.sampled_from(TOKENS))
        else:
            del data[at:]
    return bytes(data)


def _parse(reader: Callable[[Path], object], data: bytes, name: str) -> object | None:
    """The parser's result for a file holding ``data``, or None when it refused it with InputError."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_bytes(data)
        try:
            return reader(path)
        except InputError as error:
            assert error.source == str(path)  # names the file
            assert "\n" not in str(error)  # one line
            return None


def _check_cam(data: bytes) -> None:
    cam = _parse(read_cam_file, data, "00000000_cam.txt")
    if cam is not None:
        near, far = cam.depth_range
        assert 0 < near < far <= MAX_MAGNITUDE and math.isfinite(cam.depth_interval)
        assert np.all(np.isfinite(cam.extrinsic)) and np.all(np.isfinite(cam.intrinsic))


def _check_pair(data: bytes) -> None:
    pairs = _parse(read_pair_file, data, "pair.txt")
    if pairs is not None:
        for view, sources in pairs.items():
            ids = [s for s, _ in sources]
            assert view not in ids and len(set(ids)) == len(ids) and set(ids) <= set(pairs)
            assert all(math.isfinite(score) for _, score in sources)


def _check_pfm(data: bytes) -> None:
    array = _parse(read_pfm, data, "d.pfm")
    if array is not None:
        assert array.dtype == np.float32 and array.ndim in (2, 3) and array.nbytes <= len(data)
        assert _parse(read_pfm_shape, data, "d.pfm") == array.shape


def test_valid_files_parse() -> None:
    assert _parse(read_cam_file, VALID_CAM, "c_cam.txt") is not None
    assert _parse(read_pair_file, VALID_PAIR, "pair.txt") is not None
    assert _parse(read_pfm, VALID_PFM, "d.pfm") is not None


@pytest.mark.parametrize("check", [_check_cam, _check_pair, _check_pfm], ids=["cam", "pair", "pfm"])
@FUZZ
@given(data=st.binary(max_size=512))
def test_random_bytes(check: Callable[[bytes], None], data: bytes) -> None:
    check(data)


@FUZZ
@given(data=mutated(VALID_CAM))
def test_mutated_cam_files(data: bytes) -> None:
    _check_cam(data)


@FUZZ
@given(data=mutated(VALID_PAIR))
def test_mutated_pair_files(data: bytes) -> None:
    _check_pair(data)


@FUZZ
@given(data=mutated(VALID_PFM))
def test_mutated_pfm_files(data: bytes) -> None:
    _check_pfm(data)
