"""A validated index of a scene folder (MVSNet layout, docs/FOLDERS.md, "Scene folder").

:func:`load_scene_folder` checks everything a user can get wrong before any network runs: the folders
and files exist, the cam and pair files parse, every image has a cam file and a pair entry (and the other way
round), the images share one size and the optional depth maps match it. Only headers and the small text
files are read; pixels are loaded later, per view, with the ``SceneView.load_*`` methods.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.cam_file import CamFile, read_cam_file
from ramvsnet.io.images import read_image, read_image_size, read_mask
from ramvsnet.io.pair_file import PairFile, read_pair_file
from ramvsnet.io.pfm import read_pfm, read_pfm_shape

__all__ = ["IMAGE_SUFFIXES", "DepthResample", "SceneFolder", "SceneView", "load_scene_folder"]

#: Image file suffixes a scene folder may use (lower case).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class DepthResample:
    """How a stored GT map (depth or its mask) lines up with the view's image grid.

    The stored map is subsampled by keeping every ``stride``-th row and column (nearest-neighbour downscaling
    that keeps stored pixel ``stride·j`` as pixel j, as cv2.resize INTER_NEAREST does for an integer factor),
    then cropped to the image size starting at row ``top``, column ``left`` of the subsampled map. The
    identity (stride 1, no offset) is the scene-folder case; DTU's training depth uses stride 2, top 44,
    left 80.
    """

    stride: int = 1
    top: int = 0
    left: int = 0

    def apply(self, array: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """(H₀, W₀[, C]) stored map → (H, W[, C]) map on the image grid of ``size`` = (H, W)."""
        sub = array[:: self.stride, :: self.stride]
        return sub[self.top:self.top + size[0], self.left:self.left + size[1]]


@dataclass(frozen=True)
class SceneView:
    """One view of a scene: where its files are and its camera.

    Attributes:
        view_id: the id used in pair.txt and the file names.
        image_path: the RGB image.
        cam: the camera, intrinsics for the image as stored.
        image_size: (H, W) of the image, pixels.
        depth_path: GT depth (PFM), or None.
        gt_mask_path: an extra GT-validity mask image (True = valid), or None (DTU's ``depth_visual``).
        textureless_path, boundary_path: region masks (uint8 0/255), or None.
        depth_resample: how the stored depth and GT mask map onto the image grid.
        gt_mask_threshold: gray values above this are valid in ``gt_mask_path`` (DTU: 10).
    """

    view_id: int
    image_path: Path
    cam: CamFile
    image_size: tuple[int, int]
    depth_path: Path | None = None
    gt_mask_path: Path | None = None
    textureless_path: Path | None = None
    boundary_path: Path | None = None
    depth_resample: DepthResample = field(default_factory=DepthResample)
    gt_mask_threshold: int = 127

    def load_image(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""
        image = read_image(self.image_path)
        if image.shape[:2] != self.image_size:
            raise InputError(self.image_path, "size", f"is {image.shape[0]}×{image.shape[1]}, expected "
                                                      f"{self.image_size[0]}×{self.image_size[1]}")
        return image

    def _on_grid(self, path: Path, array: np.ndarray) -> np.ndarray:
        out = self.depth_resample.apply(array, self.image_size)
        if out.shape[:2] != self.image_size:
            raise InputError(path, "size", f"map of {array.shape[0]}×{array.shape[1]} does not cover the "
                                           f"{self.image_size[0]}×{self.image_size[1]} image")
        return np.ascontiguousarray(out)

    def load_depth(self) -> np.ndarray | None:
        """(H, W) float32 GT depth on the image grid, 0 where unknown (also where non-finite or masked out by
        ``gt_mask_path``); None without GT."""
        if self.depth_path is None:
            return None
        depth = self._on_grid(self.depth_path, read_pfm(self.depth_path))
        if depth.ndim != 2:
            raise InputError(self.depth_path, "header", "a depth map must have one channel ('Pf')")
        valid = np.isfinite(depth) & (depth > 0)
        if self.gt_mask_path is not None:
            valid &= self._on_grid(self.gt_mask_path, read_mask(self.gt_mask_path, self.gt_mask_threshold))
        return np.where(valid, depth, 0.0).astype(np.float32)

    def load_textureless(self) -> np.ndarray | None:
        """(H, W) bool textureless-region mask, or None."""
        return None if self.textureless_path is None else self._read_region(self.textureless_path)

    def load_boundary(self) -> np.ndarray | None:
        """(H, W) bool boundary-region mask, or None."""
        return None if self.boundary_path is None else self._read_region(self.boundary_path)

    def _read_region(self, path: Path) -> np.ndarray:
        mask = read_mask(path)
        if mask.shape != self.image_size:
            raise InputError(path, "size", f"is {mask.shape[0]}×{mask.shape[1]}, expected "
                                           f"{self.image_size[0]}×{self.image_size[1]}")
        return mask


@dataclass(frozen=True)
class SceneFolder:
    """A validated scene.

    Attributes:
        root: the scene folder.
        name: the scene's name (the folder name, or e.g. ``scan1_l3`` for a DTU scan under light 3).
        views: view id → :class:`SceneView`, in pair.txt order.
        pairs: the pair file (every view and source is in ``views``).
        image_size: (H, W) shared by all images, pixels.
    """

    root: Path
    name: str
    views: dict[int, SceneView]
    pairs: PairFile
    image_size: tuple[int, int]

    @property
    def view_ids(self) -> list[int]:
        return list(self.views)

    @property
    def has_depths(self) -> bool:
        """True when every view has GT depth."""
        return all(view.depth_path is not None for view in self.views.values())

    @property
    def has_regions(self) -> bool:
        """True when every view has both region masks."""
        return all(v.textureless_path is not None and v.boundary_path is not None
                   for v in self.views.values())

    @property
    def gt_mesh_path(self) -> Path | None:
        path = self.root / "gt" / "mesh.ply"
        return path if path.is_file() else None

    @property
    def gt_points_path(self) -> Path | None:
        path = self.root / "gt" / "points.ply"
        return path if path.is_file() else None

    @property
    def scene_json_path(self) -> Path | None:
        path = self.root / "scene.json"
        return path if path.is_file() else None

    def depth_range(self) -> tuple[float, float]:
        """(nearest, farthest) over all views' cam ranges, scene units."""
        ranges = np.array([view.cam.depth_range for view in self.views.values()])
        return float(ranges[:, 0].min()), float(ranges[:, 1].max())


def _index_images(images_dir: Path) -> dict[int, Path]:
    found: dict[int, Path] = {}
    for path in sorted(images_dir.iterdir()):
        if path.name.startswith(".") or not path.is_file():
            continue
        if path.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        if not path.stem.isdigit():
            raise InputError(path, "", "image names must be view ids, zero-padded to 8 digits (00000000.png)")
        view = int(path.stem)
        if view in found:
            raise InputError(path, "", f"view {view} has two images ({found[view].name} and {path.name})")
        found[view] = path
    return found


def check_views(pair_path: Path, images_dir: Path, image_ids: set[int], pairs: PairFile) -> None:
    """Raise InputError unless the pair file and the images list the same views, at least two."""
    for view in pairs:
        if view not in image_ids:
            raise InputError(pair_path, f"view {view}", f"has no image {view:08d}.png/.jpg in {images_dir}")
    for view in sorted(image_ids):
        if view not in pairs:
            raise InputError(pair_path, f"view {view}", f"image {view:08d} in {images_dir} is not listed")
    if len(pairs) < 2:
        raise InputError(pair_path, "", f"a scene needs at least two views, found {len(pairs)}")


def check_sizes(paths: list[Path], sizes: list[tuple[int, int]]) -> tuple[int, int]:
    """The common size of ``paths``; InputError naming the first image whose size differs from the first's."""
    first = sizes[0]
    for path, size in zip(paths, sizes):
        if size != first:
            raise InputError(path, "size", f"is {size[0]}×{size[1]} but {paths[0].name} is "
                                           f"{first[0]}×{first[1]} (a scene's images must share one size)")
    return first


def _require_dir(path: Path) -> Path:
    if not path.is_dir():
        raise InputError(path, "", "missing folder")
    return path


def load_scene_folder(root: str | Path) -> SceneFolder:
    """Index and validate a scene folder.

    Args:
        root: the scene folder (``images/``, ``cams/``, ``pair.txt``, optional ``depths/``, ``regions/``).

    Returns:
        The :class:`SceneFolder`, views in pair.txt order.

    Raises:
        InputError: naming the file (and field) at fault: a missing folder or file, fewer than two views,
            images and pair.txt that disagree, images of mixed sizes, a depth map or region mask whose size
            differs from the images, a malformed cam, pair or PFM header.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "", "not a scene folder (no such folder)")
    images_dir = _require_dir(root / "images")
    cams_dir = _require_dir(root / "cams")
    pair_path = root / "pair.txt"
    if not pair_path.is_file():
        raise InputError(pair_path, "", "missing file")
    images = _index_images(images_dir)
    if not images:
        raise InputError(images_dir, "", "no .png or .jpg images")
    pairs = read_pair_file(pair_path)
    check_views(pair_path, images_dir, set(images), pairs)
    order = list(pairs)
    paths = [images[view] for view in order]
    size = check_sizes(paths, [read_image_size(path) for path in paths])
    views: dict[int, SceneView] = {}
    depths_dir, regions_dir = root / "depths", root / "regions"
    for view in order:
        cam_path = cams_dir / f"{view:08d}_cam.txt"
        if not cam_path.is_file():
            raise InputError(cam_path, "", f"missing cam file of view {view}")
        depth_path = depths_dir / f"{view:08d}.pfm"
        if depth_path.is_file():
            shape = read_pfm_shape(depth_path)
            if shape != size:
                got = "×".join(map(str, shape))
                raise InputError(depth_path, "size", f"is {got}, the images are {size[0]}×{size[1]}")
        else:
            depth_path = None
        regions = []
        for kind in ("textureless", "boundary"):
            path = regions_dir / f"{view:08d}_{kind}.png"
            if path.is_file():
                region_size = read_image_size(path)
                if region_size != size:
                    raise InputError(path, "size", f"is {region_size[0]}×{region_size[1]}, the images are "
                                                   f"{size[0]}×{size[1]}")
            regions.append(path if path.is_file() else None)
        views[view] = SceneView(view_id=view, image_path=images[view], cam=read_cam_file(cam_path),
                                image_size=size, depth_path=depth_path, textureless_path=regions[0],
                                boundary_path=regions[1])
    return SceneFolder(root=root, name=root.resolve().name, views=views, pairs=pairs, image_size=size)
