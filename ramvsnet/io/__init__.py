"""File formats: cam files, pair files, PFM float maps, images and masks, atomic writes."""

from ramvsnet.io.atomic import atomic_directory, atomic_path
from ramvsnet.io.cam_file import DEFAULT_DEPTH_NUM, CamFile, read_cam_file, write_cam_file
from ramvsnet.io.images import read_image, read_image_size, read_mask, write_image, write_mask
from ramvsnet.io.pair_file import PairFile, read_pair_file, write_pair_file
from ramvsnet.io.pfm import read_pfm, read_pfm_shape, write_pfm

__all__ = [
    "DEFAULT_DEPTH_NUM",
    "CamFile",
    "PairFile",
    "atomic_directory",
    "atomic_path",
    "read_cam_file",
    "read_image",
    "read_image_size",
    "read_mask",
    "read_pair_file",
    "read_pfm",
    "read_pfm_shape",
    "write_cam_file",
    "write_image",
    "write_mask",
    "write_pair_file",
    "write_pfm",
]
