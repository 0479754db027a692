"""Images and masks on disk (PNG, JPEG, anything OpenCV reads).

Images in memory are (H, W, 3) uint8 RGB; masks are (H, W) bool, stored as single-channel uint8 0/255 PNGs.

A PNG or JPEG header declaring more pixels than a file of its size can hold is refused before anything is decoded
(:data:`MAX_PIXELS_PER_BYTE`), so a damaged or hostile header never makes the decoder allocate gigabytes.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path

__all__ = ["MAX_PIXELS_PER_BYTE", "read_image", "read_image_size", "read_mask", "write_image", "write_mask"]

#: The most pixels a PNG or JPEG file can hold per byte of its size: deflate expands at most 1032-fold and a PNG
#: pixel takes at least 1 bit (8 pixels a byte); a JPEG codes every 8×8 block with at least one bit (512 a byte).
#: A header declaring more is damaged or hostile.
MAX_PIXELS_PER_BYTE = 1032 * 8


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"  # the IEND chunk type and its CRC: the last 8 bytes of every complete PNG


def _decode(path: Path, flags: int) -> np.ndarray:
    try:
        raw = np.fromfile(str(path), dtype=np.uint8)
    except OSError as error:
        raise InputError(path, "", f"cannot read image ({error.strerror or error})") from None
    # libpng prints its own line on stderr for a cut-off PNG before OpenCV gives up; catch that case first
    if raw[:8].tobytes() == _PNG_SIGNATURE and _PNG_IEND not in raw[-4096:].tobytes():
        raise InputError(path, "", "not a readable image (truncated PNG: no IEND chunk at the end)")
    head = raw[:32].tobytes()
    declared = _png_size(head)
    if declared is None and head[:2] == b"\xff\xd8":
        declared = _jpeg_size_of(raw[:1 << 20].tobytes())
    if declared is not None:  # before the decoder allocates what the header declares
        _check_declared(path, declared, int(raw.size))
    image = cv2.imdecode(raw, flags) if raw.size else None
    if image is None:
        raise InputError(path, "", "not a readable image (corrupt or unsupported format)")
    return image


def read_image(path: str | Path) -> np.ndarray:
    """Read an image as (H, W, 3) uint8 RGB (gray repeated to 3 channels, alpha dropped, 16-bit scaled).

    Raises:
        InputError: the file is missing or not a readable image.
    """
    bgr = _decode(Path(path), cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr[..., ::-1])


def read_mask(path: str | Path, threshold: int = 127) -> np.ndarray:
    """Read a mask image as (H, W) bool, True where the gray value is above ``threshold``.

    Raises:
        InputError: the file is missing or not a readable image.
    """
    return _decode(Path(path), cv2.IMREAD_GRAYSCALE) > threshold


def _encode_to(path: str | Path, image: np.ndarray) -> None:
    suffix = Path(path).suffix or ".png"
    ok, encoded = cv2.imencode(suffix, image)
    if not ok:
        raise ValueError(f"OpenCV cannot encode an image as {suffix!r}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(encoded.tobytes())


def write_image(path: str | Path, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB (or (H, W) gray) image atomically; the format follows the suffix."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or not (rgb.ndim == 2 or (rgb.ndim == 3 and rgb.shape[2] == 3)):
        raise ValueError(f"write_image needs uint8 (H, W, 3) or (H, W), got {rgb.dtype} {rgb.shape}")
    _encode_to(path, rgb if rgb.ndim == 2 else np.ascontiguousarray(rgb[..., ::-1]))


def write_mask(path: str | Path, mask: np.ndarray) -> None:
    """Write an (H, W) boolean mask atomically as uint8 0/255 (use a lossless suffix such as .png)."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"write_mask needs (H, W), got shape {mask.shape}")
    _encode_to(path, np.where(mask.astype(bool), 255, 0).astype(np.uint8))


def _png_size(head: bytes) -> tuple[int, int] | None:
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) >= 24:
        width, height = struct.unpack(">II", head[16:24])
        return height, width
    return None


def _jpeg_size_of(data: bytes) -> tuple[int, int] | None:
    """(H, W) from the first start-of-frame marker of JPEG bytes, or None when there is none before the scan."""
    sof = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
    if data[:2] != b"\xff\xd8":
        return None
    at = 2
    while at < len(data):
        if data[at] != 0xFF:
            return None
        while at < len(data) and data[at] == 0xFF:
            at += 1
        if at >= len(data):
            return None
        marker = data[at]
        at += 1
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            continue
        if at + 2 > len(data):
            return None
        length = struct.unpack(">H", data[at:at + 2])[0]
        if marker in sof:
            if at + 7 > len(data):
                return None
            height, width = struct.unpack(">HH", data[at + 3:at + 7])
            return height, width
        if marker == 0xDA or length < 2:  # scan data follows 0xDA; a SOF always comes before it
            return None
        at += length
    return None


def _check_declared(path: Path, size: tuple[int, int], file_bytes: int) -> None:
    """InputError when the header's (H, W) needs more bytes than the file has (see :data:`MAX_PIXELS_PER_BYTE`)."""
    height, width = size
    if height * width > MAX_PIXELS_PER_BYTE * file_bytes:
        raise InputError(path, "header", f"declares {width}×{height} pixels, more than a file of {file_bytes} "
                                         "bytes can hold (truncated or damaged)")


def read_image_size(path: str | Path) -> tuple[int, int]:
    """(H, W) of an image, read from the PNG or JPEG header when possible (else by decoding it).

    Raises:
        InputError: the file is missing or not a readable image.
    """
    path = Path(path)
    try:
        file_bytes = path.stat().st_size
        with path.open("rb") as file:
            head = file.read(32)
            size = _png_size(head)
            if size is None and head[:2] == b"\xff\xd8":
                # markers before the frame header are short (tables, EXIF, ICC): 1 MiB holds them in practice
                size = _jpeg_size_of(head + file.read(1 << 20))
    except OSError as error:
        raise InputError(path, "", f"cannot read image ({error.strerror or error})") from None
    if size is not None and size[0] > 0 and size[1] > 0:
        _check_declared(path, size, file_bytes)
        return size
    image = _decode(path, cv2.IMREAD_UNCHANGED)
    return int(image.shape[0]), int(image.shape[1])
