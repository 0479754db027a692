"""Training supervision: sided-distance ground truth, per-stage GT targets and the RA-MVSNet loss."""

from ramvsnet.supervision.losses import LossBreakdown, LossConfig, masked_l1, mvs_loss
from ramvsnet.supervision.sided_distance import (
    SidedDistance,
    distance_to_target,
    nearest_distance_bruteforce,
    sided_distance_exact,
    sided_distance_kdtree,
    sided_distance_patch,
)
from ramvsnet.supervision.targets import StageTarget, stage_stride, stage_target, valid_depth_mask

__all__ = [
    "LossBreakdown",
    "LossConfig",
    "SidedDistance",
    "StageTarget",
    "distance_to_target",
    "masked_l1",
    "mvs_loss",
    "nearest_distance_bruteforce",
    "sided_distance_exact",
    "sided_distance_kdtree",
    "sided_distance_patch",
    "stage_stride",
    "stage_target",
    "valid_depth_mask",
]
