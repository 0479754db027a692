"""Portable float maps (``.pfm``): depth and confidence maps.

Header: ``PF`` (3 channels) or ``Pf`` (1 channel), then ``W H``, then a scale whose sign gives the byte order
(negative: little-endian, positive: big-endian); then H·W·C float32 values, rows stored BOTTOM row first.
:func:`read_pfm` returns rows top first, as images are indexed everywhere else.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path

__all__ = ["read_pfm", "read_pfm_shape", "write_pfm"]


def _header_token(data: bytes, pos: int) -> tuple[bytes, int]:
    """The next whitespace-delimited token from ``pos`` and the position just after the single delimiter."""
    while pos < len(data) and data[pos:pos + 1].isspace():
        pos += 1
    end = pos
    while end < len(data) and not data[end:end + 1].isspace():
        end += 1
    return data[pos:end], end + 1


def read_pfm(path: str | Path) -> np.ndarray:
    """Read a PFM file.

    Args:
        path: the ``.pfm`` file.

    Returns:
        float32 array, (H, W) for ``Pf`` or (H, W, 3) for ``PF``, top row first, native byte order.

    Raises:
        InputError: field ``"header"`` for a bad magic, size or scale; ``"data"`` when the file holds fewer or
            more values than the header announces (truncated file).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputError(path, "", f"cannot read PFM file ({error.strerror or error})") from None
    magic, pos = _header_token(data, 0)
    if magic not in (b"PF", b"Pf"):
        raise InputError(path, "header", f"not a PFM file (magic {magic[:8]!r}, expected b'PF' or b'Pf')")
    channels = 3 if magic == b"PF" else 1
    width_token, pos = _header_token(data, pos)
    height_token, pos = _header_token(data, pos)
    scale_token, pos = _header_token(data, pos)
    try:
        width, height = int(width_token), int(height_token)
        scale = float(scale_token)
    except ValueError:
        raise InputError(path, "header", f"bad size or scale {width_token[:16]!r} {height_token[:16]!r} "
                                         f"{scale_token[:16]!r}") from None
    if width <= 0 or height <= 0 or scale == 0 or not np.isfinite(scale):
        raise InputError(path, "header", f"bad size {width}×{height} or scale {scale}")
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    expected = width * height * channels * 4
    payload = data[pos:]
    if len(payload) != expected:
        raise InputError(path, "data", f"header announces {width}×{height}×{channels} floats "
                                       f"({expected} bytes) but the file holds {len(payload)} (truncated?)")
    array = np.frombuffer(payload, dtype=dtype).reshape(height, width, channels)
    array = np.ascontiguousarray(array[::-1]).astype(np.float32)
    return array[..., 0] if channels == 1 else array


def write_pfm(path: str | Path, array: np.ndarray) -> None:
    """Write a float map atomically (little-endian, scale −1).

    Args:
        path: the ``.pfm`` file.
        array: (H, W), (H, W, 1) or (H, W, 3), any float dtype (stored as float32), top row first.
    """
    array = np.asarray(array)
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[..., 0]
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] == 3)):
        raise ValueError(f"write_pfm needs (H, W) or (H, W, 3), got shape {array.shape}")
    height, width = array.shape[:2]
    magic = b"Pf" if array.ndim == 2 else b"PF"
    body = np.ascontiguousarray(array[::-1], dtype="<f4").tobytes()
    with atomic_path(path) as tmp:
        tmp.write_bytes(magic + b"\n" + f"{width} {height}\n-1.0\n".encode("ascii") + body)


def read_pfm_shape(path: str | Path) -> tuple[int, ...]:
    """Shape (H, W) or (H, W, 3) announced by a PFM header, without reading the data.

    Raises:
        InputError: field ``"header"`` for a bad header; empty field when the file cannot be read.
    """
    path = Path(path)
    try:
        with path.open("rb") as file:
            head = file.read(256)
    except OSError as error:
        raise InputError(path, "", f"cannot read PFM file ({error.strerror or error})") from None
    magic, pos = _header_token(head, 0)
    if magic not in (b"PF", b"Pf"):
        raise InputError(path, "header", f"not a PFM file (magic {magic[:8]!r}, expected b'PF' or b'Pf')")
    width_token, pos = _header_token(head, pos)
    height_token, _ = _header_token(head, pos)
    try:
        width, height = int(width_token), int(height_token)
    except ValueError:
        raise InputError(path, "header", f"bad size {width_token[:16]!r} {height_token[:16]!r}") from None
    return (height, width) if magic == b"Pf" else (height, width, 3)
