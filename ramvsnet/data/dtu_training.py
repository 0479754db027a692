"""DTU's training layout, as MVSNet and CasMVSNet distribute it (``dtu_training.zip`` plus ``Depths_raw.zip``)::

    ROOT/Rectified/scan{N}_train/rect_{v+1:03d}_{light}_r5000.png   512×640 RGB, lights 0..6
    ROOT/Cameras/train/{v:08d}_cam.txt                              cams for the 1/4-size (128×160) image
    ROOT/Cameras/pair.txt                                           one pair file shared by all scans
    ROOT/Depths_raw/scan{N}/depth_map_{v:04d}.pfm                   1200×1600 GT depth, mm
    ROOT/Depths_raw/scan{N}/depth_visual_{v:04d}.png                1200×1600 GT validity mask (> 10 valid)

The 512×640 images were made from DTU's 1200×1600 images by halving them to 600×800 and cutting the centre
512×640; the 1/4 cams divide fx, fy, cx, cy of the 512×640 image by 4 (the strided-feature convention, no
half-pixel shift). So the intrinsics of the stored image are the cam file's times 4 on fx, fy, cx, cy
(:func:`ramvsnet.geometry.projection.scale_intrinsics_for_stride` with stride 1/4), and the full-resolution
depth lines up with the image after keeping every second row and column (pixel 2j, what cv2.resize
INTER_NEAREST does for a factor 1/2) and cutting the centre 512×640 (rows 44.., columns 80..).

:func:`load_dtu_training` returns one :class:`SceneFolder` per (scan, light), named ``scan{N}_l{light}``, so
the dataset treats DTU exactly like scene folders; each item then uses one lighting for all its views, as
MVSNet and CasMVSNet train.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ramvsnet.data.scene_folder import DepthResample, SceneFolder, SceneView, check_sizes
from ramvsnet.errors import InputError
from ramvsnet.geometry.projection import scale_intrinsics_for_stride
from ramvsnet.io.cam_file import CamFile, read_cam_file
from ramvsnet.io.images import read_image_size
from ramvsnet.io.pair_file import read_pair_file
from ramvsnet.io.pfm import read_pfm_shape

__all__ = [
    "DTU_LIGHTS",
    "DTU_MASK_THRESHOLD",
    "DTU_TEST_SCANS",
    "DTU_TRAIN_SCANS",
    "DTU_VAL_SCANS",
    "DTULayout",
    "find_dtu_scans",
    "load_dtu_training",
]

#: The MVSNet split of DTU (lists/dtu/{train,val,test}.txt of MVSNet and its descendants).
DTU_TRAIN_SCANS = (
    2, 6, 7, 8, 14, 16, 18, 19, 20, 22, 30, 31, 36, 39, 41, 42, 44, 45, 46, 47, 50, 51, 52, 53, 55, 57, 58, 60,
    61, 63, 64, 65, 68, 69, 70, 71, 72, 74, 76, 83, 84, 85, 87, 88, 89, 90, 91, 92, 93, 94, 95, 96, 97, 98, 99,
    100, 101, 102, 103, 104, 105, 107, 108, 109, 111, 112, 113, 115, 116, 119, 120, 121, 122, 123, 124, 125,
    126, 127, 128,
)
DTU_VAL_SCANS = (3, 5, 17, 21, 28, 35, 37, 38, 40, 43, 56, 59, 66, 67, 82, 86, 106, 117)
DTU_TEST_SCANS = (1, 4, 9, 10, 11, 12, 13, 15, 23, 24, 29, 32, 33, 34, 48, 49, 62, 75, 77, 110, 114, 118)

#: ``depth_visual`` gray values above this mark valid GT (as CasMVSNet reads them).
DTU_MASK_THRESHOLD = 10

#: Lighting conditions per view (index 3 is the brightest, uniform one).
DTU_LIGHTS = tuple(range(7))


@dataclass(frozen=True)
class DTULayout:
    """Sizes of the DTU training files (the defaults are the real ones; tests use a tiny copy).

    Attributes:
        image_size: (H, W) of the rectified images.
        cam_downscale: the cam files are for the image divided by this factor (strided convention).
        raw_depth_size: (H, W) of ``Depths_raw`` maps.
        depth_stride: the raw depth is subsampled by this factor before the centre crop.
    """

    image_size: tuple[int, int] = (512, 640)
    cam_downscale: int = 4
    raw_depth_size: tuple[int, int] = (1200, 1600)
    depth_stride: int = 2

    @property
    def depth_resample(self) -> DepthResample:
        """Raw depth → image grid: stride 2, then the centre crop (rows 44.., columns 80.. for DTU)."""
        half_h = -(-self.raw_depth_size[0] // self.depth_stride)
        half_w = -(-self.raw_depth_size[1] // self.depth_stride)
        return DepthResample(stride=self.depth_stride, top=(half_h - self.image_size[0]) // 2,
                             left=(half_w - self.image_size[1]) // 2)

    def image_cam(self, cam: CamFile) -> CamFile:
        """The cam of the stored image from a 1/``cam_downscale`` cam file (fx, fy, cx, cy times the factor)."""
        intrinsic = scale_intrinsics_for_stride(cam.intrinsic, 1.0 / self.cam_downscale)
        return CamFile(cam.extrinsic, intrinsic, cam.depth_min, cam.depth_interval, cam.depth_num, cam.depth_max)


def find_dtu_scans(root: str | Path) -> list[int]:
    """Scan numbers N with a ``Rectified/scan{N}_train`` folder, ascending."""
    rectified = Path(root) / "Rectified"
    if not rectified.is_dir():
        raise InputError(rectified, "", "missing folder (not a DTU training tree)")
    scans = []
    for path in rectified.iterdir():
        name = path.name
        if path.is_dir() and name.startswith("scan") and name.endswith("_train") and name[4:-6].isdigit():
            scans.append(int(name[4:-6]))
    return sorted(scans)


def load_dtu_training(root: str | Path, scans: Iterable[int] | None = None,
                      lights: Iterable[int] = DTU_LIGHTS, layout: DTULayout | None = None) -> list[SceneFolder]:
    """Index DTU training scans as scene folders, one per (scan, light).

    Args:
        root: the folder holding ``Rectified/``, ``Cameras/`` and (for GT depth) ``Depths_raw/``.
        scans: scan numbers (e.g. :data:`DTU_TRAIN_SCANS`); None = every scan found under ``Rectified/``.
        lights: lighting indices 0..6 to include.
        layout: file sizes; the real DTU ones by default.

    Returns:
        Scene folders in (scan, light) order. Views have GT depth when ``Depths_raw/scan{N}`` exists.

    Raises:
        InputError: a missing folder, cam, pair, image or depth file, or sizes that do not fit ``layout``.
    """
    root = Path(root)
    layout = layout or DTULayout()
    scan_list = find_dtu_scans(root) if scans is None else list(scans)
    light_list = list(lights)
    for light in light_list:
        if light not in DTU_LIGHTS:
            raise InputError("lights", "", f"DTU lights are 0..6, got {light}")
    pair_path = root / "Cameras" / "pair.txt"
    if not pair_path.is_file():
        raise InputError(pair_path, "", "missing file")
    pairs = read_pair_file(pair_path)
    cams = {}
    for view in pairs:
        cam_path = root / "Cameras" / "train" / f"{view:08d}_cam.txt"
        if not cam_path.is_file():
            raise InputError(cam_path, "", f"missing cam file of view {view}")
        cams[view] = layout.image_cam(read_cam_file(cam_path))
    resample = layout.depth_resample
    scenes = []
    for scan in scan_list:
        image_dir = root / "Rectified" / f"scan{scan}_train"
        if not image_dir.is_dir():
            raise InputError(image_dir, "", f"missing folder of scan {scan}")
        depth_dir = root / "Depths_raw" / f"scan{scan}"
        depth_paths = _depth_paths(depth_dir, list(pairs), layout) if depth_dir.is_dir() else None
        for light in light_list:
            paths = [image_dir / f"rect_{view + 1:03d}_{light}_r5000.png" for view in pairs]
            for path in paths:
                if not path.is_file():
                    raise InputError(path, "", f"missing image of scan {scan}, light {light}")
            # One header per (scan, light) keeps indexing fast; every image is checked again when loaded.
            sizes = [read_image_size(paths[0])] * len(paths)
            size = check_sizes(paths, sizes)
            if size != layout.image_size:
                raise InputError(paths[0], "size", f"is {size[0]}×{size[1]}, DTU training images are "
                                                   f"{layout.image_size[0]}×{layout.image_size[1]}")
            views = {}
            for index, view in enumerate(pairs):
                depth_path, mask_path = depth_paths[index] if depth_paths else (None, None)
                views[view] = SceneView(view_id=view, image_path=paths[index], cam=cams[view], image_size=size,
                                        depth_path=depth_path, gt_mask_path=mask_path, depth_resample=resample,
                                        gt_mask_threshold=DTU_MASK_THRESHOLD)
            scenes.append(SceneFolder(root=image_dir, name=f"scan{scan}_l{light}", views=views, pairs=pairs,
                                      image_size=size))
    return scenes


def _depth_paths(depth_dir: Path, views: list[int],
                 layout: DTULayout) -> list[tuple[Path, Path | None]]:
    out = []
    for view in views:
        depth_path = depth_dir / f"depth_map_{view:04d}.pfm"
        if not depth_path.is_file():
            raise InputError(depth_path, "", f"missing GT depth of view {view}")
        shape = read_pfm_shape(depth_path)
        if shape != layout.raw_depth_size:
            raise InputError(depth_path, "size", f"is {'×'.join(map(str, shape))}, DTU raw depth maps are "
                                                 f"{layout.raw_depth_size[0]}×{layout.raw_depth_size[1]}")
        mask_path = depth_dir / f"depth_visual_{view:04d}.png"
        out.append((depth_path, mask_path if mask_path.is_file() else None))
    return out
