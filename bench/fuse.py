"""``fuse_s_49x512x640``: fusing 49 depth maps of 512×640 with 10 source views each (static consistency).

The inputs are exact depth maps of a sphere seen by 49 cameras on an arc (tests/pointcloud/sphere_rig.py), built
in memory so the benchmark needs no other part of the pipeline. Timed: :func:`ramvsnet.pointcloud.fusion.fuse_views`
(reprojection, consistency, averaging, back-projection, colours), not the file reading.
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch

from ramvsnet.pointcloud.fusion import FusionConfig, fuse_views
from ramvsnet.pointcloud.run_views import RunViews
from tests.pointcloud.sphere_rig import make_rig


def build_views(num_views: int = 49, height: int = 512, width: int = 640, num_sources: int = 10) -> RunViews:
    rig = make_rig(num_views, height, width, arc=np.pi)
    v = num_views
    sources = [sorted((j for j in range(v) if j != i), key=lambda j: (abs(j - i), j))[:num_sources] for i in range(v)]
    images = np.zeros((v, height, width, 3), np.uint8)
    return RunViews(view_ids=list(range(v)), depths=rig.depths, confidences=np.ones_like(rig.depths),
                    intrinsics=rig.intrinsics, extrinsics=rig.extrinsics, images=images, sources=sources)


def run() -> dict[str, float]:
    torch.set_num_threads(2)
    views = build_views()
    fuse_views(build_views(4, 64, 80, 3), FusionConfig(num_sources=3))  # warm-up
    start = time.perf_counter()
    cloud = fuse_views(views, FusionConfig(num_sources=10))
    elapsed = time.perf_counter() - start
    return {"fuse_s_49x512x640": round(elapsed, 3), "fuse_points_49x512x640": float(len(cloud.points))}


if __name__ == "__main__":
    print(json.dumps(run()))
