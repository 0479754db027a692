from pathlib import Path

import numpy as np
import pytest

from ramvsnet.errors import InputError
from ramvsnet.io.pfm import read_pfm, read_pfm_shape, write_pfm


@pytest.mark.parametrize("shape", [(5, 7), (4, 6, 3), (1, 1)])
def test_round_trip(tmp_path: Path, shape) -> None:
    array = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    array.flat[0] = np.inf
    path = tmp_path / "a.pfm"
    write_pfm(path, array.astype(np.float64))
    back = read_pfm(path)
    assert back.dtype == np.float32 and back.shape == shape
    np.testing.assert_array_equal(back, array)
    assert read_pfm_shape(path) == shape


def _raw_pfm(path: Path, array: np.ndarray, big_endian: bool) -> None:
    """A PFM written by hand: rows bottom first, byte order chosen by the scale's sign."""
    channels = 1 if array.ndim == 2 else 3
    dtype = ">f4" if big_endian else "<f4"
    header = f"{'Pf' if channels == 1 else 'PF'}\n{array.shape[1]} {array.shape[0]}\n{1.0 if big_endian else -1.0}\n"
    path.write_bytes(header.encode() + np.ascontiguousarray(np.flipud(array), dtype=dtype).tobytes())


@pytest.mark.parametrize("big_endian", [False, True])
@pytest.mark.parametrize("channels", [1, 3])
def test_reads_both_byte_orders_top_row_first(tmp_path: Path, big_endian: bool, channels: int) -> None:
    rows = np.arange(4, dtype=np.float32)[:, None] * np.ones((4, 3), np.float32)  # value = row index
    array = rows if channels == 1 else np.stack([rows, rows + 10, rows + 20], axis=-1)
    path = tmp_path / "a.pfm"
    _raw_pfm(path, array, big_endian)
    back = read_pfm(path)
    np.testing.assert_array_equal(back, array)
    assert back[0].max() == (0 if channels == 1 else 20)  # top row first


def test_writer_stores_bottom_row_first(tmp_path: Path) -> None:
    array = np.array([[1, 2], [3, 4]], np.float32)
    path = tmp_path / "a.pfm"
    write_pfm(path, array)
    data = path.read_bytes()
    assert data.startswith(b"Pf\n2 2\n-1.0\n")
    np.testing.assert_array_equal(np.frombuffer(data[-16:], "<f4"), [3, 4, 1, 2])


@pytest.mark.parametrize(("content", "field"), [
    (b"P6\n2 2\n255\n" + bytes(12), "header"),
    (b"Pf\n2 x\n-1.0\n" + bytes(16), "header"),
    (b"Pf\n2 2\n0\n" + bytes(16), "header"),
    (b"Pf\n2 2\n-1.0\n" + bytes(12), "data"),
    (b"PF\n2 2\n-1.0\n" + bytes(16), "data"),
])
def test_malformed(tmp_path: Path, content: bytes, field: str) -> None:
    path = tmp_path / "bad.pfm"
    path.write_bytes(content)
    with pytest.raises(InputError) as info:
        read_pfm(path)
    assert info.value.source == str(path) and info.value.field == field
