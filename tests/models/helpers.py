"""Tiny synthetic inputs for the network tests: a textured fronto-parallel plane seen by cameras on a line."""

from __future__ import annotations

import numpy as np
import torch

from ramvsnet.data.batch import MVSBatch
from ramvsnet.models.config import ModelConfig
from tests.scene_factory import plane_intrinsic, plane_texture

TINY_HYPOTHESES = (16, 8, 4)


def tiny_config(base: ModelConfig | None = None, **overrides) -> ModelConfig:
    """A preset with few hypotheses (16, 8, 4) so that tests stay fast."""
    base = base if base is not None else ModelConfig.ramvsnet()
    fields = {**base.__dict__, "num_hypotheses": TINY_HYPOTHESES, **overrides}
    return ModelConfig(**fields)


def plane_batch(views: int = 3, height: int = 64, width: int = 96, depth: float = 600.0, batch: int = 1,
                disparity_px: float = 2.0, seed: int = 0) -> MVSBatch:
    """An MVSBatch of a plane at ``depth`` mm rendered exactly (analytic texture) into each camera."""
    k = plane_intrinsic(height, width)
    focal = k[0, 0]
    baseline = disparity_px * depth / focal
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    images, extrinsics = [], []
    for i in range(views):
        cx = i * baseline
        x = (u - k[0, 2]) / focal * depth + cx
        y = (v - k[1, 2]) / focal * depth
        images.append(plane_texture(x, y, seed, period=5.0 * depth / focal).transpose(2, 0, 1))
        e = np.eye(4)
        e[0, 3] = -cx
        extrinsics.append(e)
    img = torch.tensor(np.stack(images), dtype=torch.float32).expand(batch, -1, -1, -1, -1).clone()
    intr = torch.tensor(k, dtype=torch.float32).expand(batch, views, 3, 3).clone()
    extr = torch.tensor(np.stack(extrinsics), dtype=torch.float32).expand(batch, -1, -1, -1).clone()
    gt = torch.full((batch, height, width), depth)
    return MVSBatch(images=img, intrinsics=intr, extrinsics=extr, depth_min=torch.full((batch,), 0.8 * depth),
                    depth_max=torch.full((batch,), 1.2 * depth), depth_gt=gt,
                    mask=torch.ones(batch, height, width, dtype=torch.bool), scene=["plane"] * batch)
