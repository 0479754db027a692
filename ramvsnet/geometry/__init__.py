"""Pure, batched, device-agnostic camera geometry: projection, plane-sweep warping, cascade hypotheses."""

from ramvsnet.geometry.hypotheses import base_interval, refined_hypotheses, stage1_hypotheses, upsample_depth
from ramvsnet.geometry.projection import (
    backproject,
    camera_to_world,
    crop_intrinsics,
    depth_to_world,
    invert_rigid,
    pixel_grid,
    project,
    relative_transform,
    scale_intrinsics_for_resize,
    scale_intrinsics_for_stride,
    transform_points,
    world_to_camera,
)
from ramvsnet.geometry.warping import WarpResult, homography_warp, source_pixel_coordinates

__all__ = [
    "WarpResult",
    "backproject",
    "base_interval",
    "camera_to_world",
    "crop_intrinsics",
    "depth_to_world",
    "homography_warp",
    "invert_rigid",
    "pixel_grid",
    "project",
    "refined_hypotheses",
    "relative_transform",
    "scale_intrinsics_for_resize",
    "scale_intrinsics_for_stride",
    "source_pixel_coordinates",
    "stage1_hypotheses",
    "transform_points",
    "upsample_depth",
    "world_to_camera",
]
