"""Tiny valid scene folders for tests: a textured fronto-parallel plane rendered exactly into each camera.

World frame = camera 0's frame (millimetres). The plane is z = ``depth``; camera i sits at (i·baseline, 0, 0)
with no rotation, so every view sees the plane at the same depth and the disparity between neighbours is
``disparity_px`` pixels. The texture is an analytic sum of sinusoids of the world (X, Y) on the plane, so each
image is the exact rendering of the same surface (no resampling).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.images import write_image, write_mask
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import write_pfm

__all__ = ["plane_intrinsic", "plane_texture", "write_plane_scene"]


def plane_intrinsic(height: int, width: int) -> np.ndarray:
    """(3, 3) pinhole intrinsics of the plane scene: focal 0.9·W, principal point at the image centre."""
    focal = 0.9 * width
    return np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])


def plane_texture(x: np.ndarray, y: np.ndarray, seed: int, period: float) -> np.ndarray:
    """RGB in [0, 1] of the plane at world points (x, y): sums of 6 random sinusoids per channel.

    Args:
        x, y: (...) world coordinates on the plane, mm.
        seed: texture seed.
        period: typical wavelength, mm.

    Returns:
        (..., 3) float64 colours.
    """
    rng = np.random.default_rng(seed)
    out = np.full(x.shape + (3,), 0.5)
    for channel in range(3):
        for _ in range(6):
            angle = rng.uniform(0, np.pi)
            freq = 2 * np.pi / (period * rng.uniform(0.5, 2.0))
            phase = rng.uniform(0, 2 * np.pi)
            out[..., channel] += 0.08 * np.sin(freq * (np.cos(angle) * x + np.sin(angle) * y) + phase)
    return np.clip(out, 0.0, 1.0)


def write_plane_scene(root: str | Path, num_views: int = 3, height: int = 64, width: int = 80,
                      depth: float = 600.0, seed: int = 0, *, disparity_px: float = 3.0,
                      texture_px: float = 6.0, regions: bool = False) -> Path:
    """Write a plane scene folder with GT depth, pair.txt and (optionally) empty region masks.

    Args:
        root: the scene folder to create.
        num_views: number of views V ≥ 2.
        height, width: image size, pixels.
        depth: plane depth in every camera, mm.
        seed: texture seed.
        disparity_px: horizontal shift of the plane between neighbouring views, pixels.
        texture_px: typical wavelength of the texture in the images, pixels (larger = smoother).
        regions: also write all-False ``regions/*_textureless.png`` and ``*_boundary.png``.

    Returns:
        ``root`` as a Path. Cam files use the 4-number depth line, range [0.8·depth, 1.2·depth], 64 planes.
    """
    root = Path(root)
    intrinsic = plane_intrinsic(height, width)
    focal = intrinsic[0, 0]
    baseline = disparity_px * depth / focal
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    depth_min, depth_max, depth_num = 0.8 * depth, 1.2 * depth, 64
    period = texture_px * depth / focal
    pairs = {}
    for i in range(num_views):
        center_x = i * baseline
        x = (u - intrinsic[0, 2]) / focal * depth + center_x
        y = (v - intrinsic[1, 2]) / focal * depth
        rgb = np.round(plane_texture(x, y, seed, period) * 255).astype(np.uint8)
        write_image(root / "images" / f"{i:08d}.png", rgb)
        extrinsic = np.eye(4)
        extrinsic[0, 3] = -center_x
        cam = CamFile(extrinsic, intrinsic, depth_min, (depth_max - depth_min) / (depth_num - 1), depth_num,
                      depth_max)
        write_cam_file(root / "cams" / f"{i:08d}_cam.txt", cam)
        write_pfm(root / "depths" / f"{i:08d}.pfm", np.full((height, width), depth, dtype=np.float32))
        if regions:
            empty = np.zeros((height, width), dtype=bool)
            write_mask(root / "regions" / f"{i:08d}_textureless.png", empty)
            write_mask(root / "regions" / f"{i:08d}_boundary.png", empty)
        others = sorted((j for j in range(num_views) if j != i), key=lambda j: (abs(j - i), j))
        pairs[i] = [(j, 100.0 / abs(j - i)) for j in others]
    write_pair_file(root / "pair.txt", pairs)
    provenance = {"generator": "tests.scene_factory.write_plane_scene", "seed": seed, "units": "mm",
                  "licence": "CC0"}
    (root / "scene.json").write_text(json.dumps(provenance, indent=2) + "\n")
    return root
