"""Resize and crop a view's arrays together, keeping its intrinsics exact.

Resizing uses cv2.resize with half-pixel centres (``scale_intrinsics_for_resize``): area averaging when
shrinking and bilinear when enlarging for images; nearest (``INTER_NEAREST_EXACT``, which rounds the same
half-pixel mapping) for depth and masks, so depth values are never blended across edges. Cropping shifts the
principal point (``crop_intrinsics``). The network needs H and W divisible by 32 (:data:`SIZE_MULTIPLE`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ramvsnet.geometry.projection import crop_intrinsics, scale_intrinsics_for_resize, scale_intrinsics_for_stride

__all__ = [
    "SIZE_MULTIPLE",
    "ViewArrays",
    "center_crop_origin",
    "crop_view",
    "enlarge_view",
    "fit_to_multiple",
    "random_crop_origin",
    "resize_cover",
    "resize_nearest",
    "resize_view",
]

#: Image sizes fed to the network must be multiples of this (three stride-2 levels plus the 3D U-Net).
SIZE_MULTIPLE = 32


@dataclass(frozen=True)
class ViewArrays:
    """The pixels of one view and the intrinsics of their grid.

    Attributes:
        image: (H, W, 3) uint8 or float32 RGB.
        intrinsic: (3, 3) float64 K of this grid.
        depth: (H, W) float32 GT depth (0 = unknown), or None.
        textureless, boundary: (H, W) bool region masks, or None.
    """

    image: np.ndarray
    intrinsic: np.ndarray
    depth: np.ndarray | None = None
    textureless: np.ndarray | None = None
    boundary: np.ndarray | None = None

    @property
    def size(self) -> tuple[int, int]:
        """(H, W) in pixels."""
        return int(self.image.shape[0]), int(self.image.shape[1])


def resize_nearest(array: np.ndarray | None, height: int, width: int) -> np.ndarray | None:
    """``array`` (H, W) resized to (height, width) by nearest neighbour under the half-pixel convention (bool masks
    stay bool); depth values are never blended. None stays None."""
    if array is None:
        return None
    if array.dtype == bool:
        return cv2.resize(array.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST_EXACT) > 0
    return cv2.resize(array, (width, height), interpolation=cv2.INTER_NEAREST_EXACT)


def resize_view(view: ViewArrays, height: int, width: int) -> ViewArrays:
    """Resize every array of ``view`` to (height, width) and rescale its intrinsics (half-pixel convention).

    Args:
        view: the view, (H, W).
        height, width: the new size, pixels (each axis scales independently).

    Returns:
        The resized view; unchanged object when the size already matches.
    """
    old_h, old_w = view.size
    if (old_h, old_w) == (height, width):
        return view
    shrink = height * width < old_h * old_w
    image = cv2.resize(view.image, (width, height),
                       interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    intrinsic = scale_intrinsics_for_resize(view.intrinsic, width / old_w, height / old_h)
    return ViewArrays(image=image, intrinsic=intrinsic, depth=resize_nearest(view.depth, height, width),
                      textureless=resize_nearest(view.textureless, height, width),
                      boundary=resize_nearest(view.boundary, height, width))


def enlarge_view(view: ViewArrays, factor: int) -> ViewArrays:
    """``view``'s image enlarged ``factor`` times on the grid where pixel factor·j is the view's pixel j (the
    stride convention of the network's stages, ``scale_intrinsics_for_stride`` with stride 1/factor), bicubic (uint8
    saturates; float may overshoot a little), the last row and column replicated beyond the last pixel centre.

    Args:
        view: the view, (H, W) image only (GT and masks are not enlarged).
        factor: integer ≥ 1.

    Returns:
        A view of (factor·H, factor·W); ``view`` itself for factor 1.

    Raises:
        ValueError: a factor below 1, or a view with GT depth or masks.
    """
    if factor < 1:
        raise ValueError(f"factor must be an integer ≥ 1, got {factor}")
    if factor == 1:
        return view
    if view.depth is not None or view.textureless is not None or view.boundary is not None:
        raise ValueError("enlarge_view enlarges images only; drop GT depth and masks first")
    height, width = view.size
    warp = np.array([[factor, 0.0, 0.0], [0.0, factor, 0.0]])
    image = cv2.warpAffine(view.image, warp, (factor * width, factor * height), flags=cv2.INTER_CUBIC,
                           borderMode=cv2.BORDER_REPLICATE)
    return ViewArrays(image=image, intrinsic=scale_intrinsics_for_stride(view.intrinsic, 1.0 / factor))


def crop_view(view: ViewArrays, top: int, left: int, height: int, width: int) -> ViewArrays:
    """Cut the window rows [top, top+height), columns [left, left+width) out of every array of ``view``.

    Raises:
        ValueError: the window does not lie inside the view.
    """
    h, w = view.size
    if top < 0 or left < 0 or top + height > h or left + width > w:
        raise ValueError(f"crop {height}×{width} at ({top}, {left}) does not fit a {h}×{w} view")
    if (top, left, height, width) == (0, 0, h, w):
        return view

    def cut(array: np.ndarray | None) -> np.ndarray | None:
        return None if array is None else np.ascontiguousarray(array[top:top + height, left:left + width])

    return replace(view, image=cut(view.image), intrinsic=crop_intrinsics(view.intrinsic, left, top),
                   depth=cut(view.depth), textureless=cut(view.textureless), boundary=cut(view.boundary))


def center_crop_origin(size: tuple[int, int], crop: tuple[int, int]) -> tuple[int, int]:
    """(top, left) of a centred ``crop`` = (h, w) window in an image of ``size`` = (H, W)."""
    return (size[0] - crop[0]) // 2, (size[1] - crop[1]) // 2


def random_crop_origin(rng: np.random.Generator, size: tuple[int, int],
                       crop: tuple[int, int]) -> tuple[int, int]:
    """(top, left) of a uniformly random ``crop`` window inside ``size`` (both (H, W))."""
    return int(rng.integers(0, size[0] - crop[0] + 1)), int(rng.integers(0, size[1] - crop[1] + 1))


def resize_cover(size: tuple[int, int], target: tuple[int, int]) -> tuple[int, int]:
    """The size (H', W') of ``size`` scaled uniformly by the smallest factor that covers ``target``.

    Images already at least as large as ``target`` on the tighter axis are still scaled (down) so that a crop
    keeps as much of the view as possible; the result is ≥ ``target`` on both axes.
    """
    scale = max(target[0] / size[0], target[1] / size[1])
    height = max(target[0], math.ceil(size[0] * scale - 1e-6))
    width = max(target[1], math.ceil(size[1] * scale - 1e-6))
    return height, width


def fit_to_multiple(size: tuple[int, int], max_size: int | None = None,
                    multiple: int = SIZE_MULTIPLE) -> tuple[int, int]:
    """The size a whole view is resized to when no crop is wanted.

    The view is first scaled uniformly so that its longer side is at most ``max_size`` (never enlarged), then
    each side is rounded to the nearest multiple of ``multiple`` (at least one multiple); the small aspect
    change that rounding makes is carried exactly by the intrinsics.
    """
    scale = 1.0 if max_size is None else min(1.0, max_size / max(size))

    def snap(length: int) -> int:
        return max(multiple, int(math.floor(length * scale / multiple + 0.5)) * multiple)

    return snap(size[0]), snap(size[1])
