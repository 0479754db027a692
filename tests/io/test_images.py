from pathlib import Path

import cv2
import numpy as np
import pytest

from ramvsnet.errors import InputError
from ramvsnet.io.images import read_image, read_image_size, read_mask, write_image, write_mask


def test_rgb_round_trip_and_channel_order(tmp_path: Path) -> None:
    rgb = np.random.default_rng(0).integers(0, 256, size=(6, 9, 3), dtype=np.uint8)
    rgb[0, 0] = [255, 0, 0]
    path = tmp_path / "a.png"
    write_image(path, rgb)
    np.testing.assert_array_equal(read_image(path), rgb)
    assert tuple(cv2.imread(str(path))[0, 0]) == (0, 0, 255)  # stored as BGR on disk, red stays red


def test_grayscale_becomes_three_channels(tmp_path: Path) -> None:
    gray = np.arange(12, dtype=np.uint8).reshape(3, 4)
    path = tmp_path / "g.png"
    cv2.imwrite(str(path), gray)
    image = read_image(path)
    assert image.shape == (3, 4, 3)
    np.testing.assert_array_equal(image[..., 1], gray)


def test_mask_round_trip_stored_as_0_255(tmp_path: Path) -> None:
    mask = np.random.default_rng(1).random((5, 7)) > 0.5
    path = tmp_path / "m.png"
    write_mask(path, mask)
    np.testing.assert_array_equal(read_mask(path), mask)
    assert set(np.unique(cv2.imread(str(path), cv2.IMREAD_UNCHANGED))) <= {0, 255}


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_size_from_header(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"a{suffix}"
    write_image(path, np.zeros((37, 53, 3), np.uint8))
    assert read_image_size(path) == (37, 53)


def test_unreadable_images(tmp_path: Path) -> None:
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    for path in (bad, tmp_path / "missing.png"):
        with pytest.raises(InputError) as info:
            read_image(path)
        assert info.value.source == str(path)
        with pytest.raises(InputError):
            read_image_size(path)


@pytest.mark.parametrize("keep", [0.5, 0.95, 0.999])
def test_truncated_png_is_refused_without_libpng_noise(tmp_path: Path, capfd: pytest.CaptureFixture[str],
                                                       keep: float) -> None:
    path = tmp_path / "00000000.png"
    write_image(path, np.random.default_rng(0).integers(0, 256, (32, 40, 3), dtype=np.uint8))
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])
    with pytest.raises(InputError) as info:
        read_image(path)
    assert info.value.source == str(path)
    assert capfd.readouterr().err == ""
