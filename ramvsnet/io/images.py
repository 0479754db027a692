"""Images and masks on disk (PNG, JPEG, anything OpenCV reads).

Images in memory are (H, W, 3) uint8 RGB; masks are (H, W) bool, stored as single-channel uint8 0/255 PNGs.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path

__all__ = ["read_image", "read_image_size", "read_mask", "write_image", "write_mask"]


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


def _jpeg_size(path: Path) -> tuple[int, int] | None:
    sof = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
    with path.open("rb") as file:
        if file.read(2) != b"\xff\xd8":
            return None
        while True:
            byte = file.read(1)
            while byte == b"\xff":
                byte = file.read(1)
            if not byte:
                return None
            marker = byte[0]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                continue
            length_bytes = file.read(2)
            if len(length_bytes) < 2:
                return None
            length = struct.unpack(">H", length_bytes)[0]
            if marker in sof:
                data = file.read(5)
                if len(data) < 5:
                    return None
                height, width = struct.unpack(">HH", data[1:5])
                return height, width
            file.seek(length - 2, 1)
            # scan data would follow 0xDA; a SOF always comes before it
            if marker == 0xDA:
                return None


def read_image_size(path: str | Path) -> tuple[int, int]:
    """(H, W) of an image, read from the PNG or JPEG header when possible (else by decoding it).

    Raises:
        InputError: the file is missing or not a readable image.
    """
    path = Path(path)
    try:
        with path.open("rb") as file:
            head = file.read(32)
        size = _png_size(head)
        if size is None and head[:2] == b"\xff\xd8":
            size = _jpeg_size(path)
    except OSError as error:
        raise InputError(path, "", f"cannot read image ({error.strerror or error})") from None
    if size is not None and size[0] > 0 and size[1] > 0:
        return size
    image = _decode(path, cv2.IMREAD_UNCHANGED)
    return int(image.shape[0]), int(image.shape[1])
