"""The typed batch that flows from the datasets to the model and the losses."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch
from torch import Tensor


@dataclass
class MVSBatch:
    """One batch of reference views with their source views.

    View 0 of every sample is the reference view; views 1..V-1 are its sources in pair.txt order.

    Attributes:
        images: (B, V, 3, H, W) float32 RGB in [0, 1].
        intrinsics: (B, V, 3, 3) float32 pixel intrinsics for the images as given (pixel centres at integer
            coordinates, OpenCV convention).
        extrinsics: (B, V, 4, 4) float32 world-to-camera transforms, scene units (DTU: millimetres).
        depth_min: (B,) float32 nearest depth of the reference view's range, scene units.
        depth_max: (B,) float32 farthest depth of the reference view's range, scene units.
        depth_gt: (B, H, W) float32 ground-truth depth of the reference view, or None; 0 where unknown.
        mask: (B, H, W) bool, True where ``depth_gt`` is valid, or None.
        scene: the scene name of each sample.
        view_ids: (B, V) int64 view ids as in pair.txt.
    """

    images: Tensor
    intrinsics: Tensor
    extrinsics: Tensor
    depth_min: Tensor
    depth_max: Tensor
    depth_gt: Tensor | None = None
    mask: Tensor | None = None
    scene: list[str] = field(default_factory=list)
    view_ids: Tensor | None = None

    @property
    def num_views(self) -> int:
        return int(self.images.shape[1])

    def to(self, device: torch.device | str) -> MVSBatch:
        """Moves every tensor to ``device``."""
        def move(t: Tensor | None) -> Tensor | None:
            return None if t is None else t.to(device, non_blocking=True)

        return replace(
            self,
            images=move(self.images),
            intrinsics=move(self.intrinsics),
            extrinsics=move(self.extrinsics),
            depth_min=move(self.depth_min),
            depth_max=move(self.depth_max),
            depth_gt=move(self.depth_gt),
            mask=move(self.mask),
            view_ids=move(self.view_ids),
        )
