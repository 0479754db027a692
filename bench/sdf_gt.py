"""Sided-distance ground truth for one training sample: k×k patch search (k = 5) versus exact search.

The sample: a 512×640 GT depth map of a smooth synthetic surface (a tilted, gently waving sheet at DTU
depths, 600–720 mm) with DTU-like intrinsics (f = 1446 px), valid inside an ellipse covering ~78 % of the
image, like DTU's object masks. Its three cascade stages, with the cascade's shapes:

- stage 1: 64 planes at 128×160 (stride 4), uniform over DTU's range [425, 935] mm;
- stage 2: 32 planes at 256×320 (stride 2), spacing 5.3 mm, centred on the GT plus N(0, 3 mm) noise;
- stage 3: 8 planes at 512×640 (stride 1), spacing 2.65 mm, centred on the GT plus N(0, 1 mm) noise.

What is timed, for all three stages together, wall-clock on this machine's CPU (torch's default threads):

- ``sdf_gt_patch_s``: ``stage_target`` (GT at the stage's resolution) + ``sided_distance_patch`` (k = 5),
  the median of 3 runs; this is exactly what the loss computes per sample.
- ``sdf_gt_exact_s``: the brute-force global nearest neighbour (``nearest_distance_bruteforce``: chunked
  float64 matmul distances and a min, as ``sided_distance_exact`` runs it) for every (valid pixel, plane)
  query against every valid GT point of the stage.
- ``sdf_gt_exact_kdtree_s``: the same exact answer with scipy's ``cKDTree``: the tree build over all valid
  GT points, plus the queries (``workers=-1``) of a random tenth of the valid pixels (all their planes)
  scaled ×10 (an unbiased estimate; timing all of them takes minutes on 2 cores).
- ``sdf_gt_speedup`` = exact / patch; ``sdf_gt_kdtree_speedup`` = kd-tree / patch.
- ``sdf_gt_target_err_mean``: mean |tanh(patch/τ_s) − tanh(exact/τ_s)| (τ_s = 10 spacings) over the
  subset of queries below, i.e. how much the patch search changes the training target;
  ``sdf_gt_patch_err_near_mm``: mean |patch − exact| in mm over those of them with |exact| ≤ one spacing
  (the band that θ = 0.1 keeps).

Note: brute force over all queries would take hours here (it is O(queries × points), ~7·10¹¹ pairs), so
it is timed on a fixed random subset of the valid pixels of each stage (all their planes; about 10⁹
query-point pairs per stage) and scaled linearly to the full query count, which is exact for this method:
its cost is the same per query.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import torch

from ramvsnet.geometry.projection import backproject
from ramvsnet.supervision.sided_distance import (
    distance_to_target,
    nearest_distance_bruteforce,
    sided_distance_patch,
)
from ramvsnet.supervision.targets import stage_target

HEIGHT, WIDTH = 512, 640
FOCAL = 1446.0
BASE_INTERVAL = 2.65  # mm, DTU's 2.5 mm × 1.06 (CasMVSNet)
DEPTH_RANGE = (425.0, 935.0)
PAIRS_PER_STAGE = 1.0e9  # size of the brute-force subset
KDTREE_FRACTION = 10  # the k-d tree queries one pixel in this many


@dataclass
class StageCase:
    depth: torch.Tensor  # (1, H_s, W_s) stage GT
    mask: torch.Tensor  # (1, H_s, W_s)
    intrinsics: torch.Tensor  # (1, 3, 3)
    hypotheses: torch.Tensor  # (1, D, H_s, W_s)
    spacing: float


def synthetic_sample() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(1, H, W) depth in mm, (1, H, W) mask and (1, 3, 3) intrinsics of the smooth synthetic surface."""
    v, u = torch.meshgrid(torch.arange(HEIGHT, dtype=torch.float32), torch.arange(WIDTH, dtype=torch.float32),
                          indexing="ij")
    depth = (660.0 + 0.08 * (u - WIDTH / 2) - 0.05 * (v - HEIGHT / 2)
             + 25.0 * torch.sin(2 * math.pi * u / 420.0) * torch.cos(2 * math.pi * v / 380.0))
    mask = ((u - WIDTH / 2) / (0.5 * WIDTH)) ** 2 + ((v - HEIGHT / 2) / (0.5 * HEIGHT)) ** 2 <= 1.0
    k = torch.tensor([[FOCAL, 0.0, (WIDTH - 1) / 2], [0.0, FOCAL, (HEIGHT - 1) / 2], [0.0, 0.0, 1.0]])
    return depth[None], mask[None], k[None]


def stage_cases(generator: torch.Generator) -> list[StageCase]:
    depth, mask, k = synthetic_sample()
    cases = []
    for planes, stride, noise in ((64, 4, None), (32, 2, 3.0), (8, 1, 1.0)):
        target = stage_target(depth, mask, k, (HEIGHT // stride, WIDTH // stride))
        if noise is None:
            spacing = (DEPTH_RANGE[1] - DEPTH_RANGE[0]) / (planes - 1)
            hyp = torch.linspace(*DEPTH_RANGE, planes).view(1, planes, 1, 1).expand(
                1, planes, *target.depth.shape[-2:]).contiguous()
        else:
            spacing = stride * BASE_INTERVAL
            centre = torch.where(target.mask, target.depth, torch.full_like(target.depth, 660.0))
            centre = centre + noise * torch.randn(centre.shape, generator=generator)
            offsets = (torch.arange(planes, dtype=torch.float32) - (planes - 1) / 2) * spacing
            hyp = centre.unsqueeze(1) + offsets.view(1, planes, 1, 1)
        cases.append(StageCase(target.depth, target.mask, target.intrinsics, hyp, spacing))
    return cases


def time_patch(depth: torch.Tensor, mask: torch.Tensor, k: torch.Tensor, cases: list[StageCase]) -> float:
    start = time.perf_counter()
    for case in cases:
        target = stage_target(depth, mask, k, tuple(case.depth.shape[-2:]))
        sided_distance_patch(target.depth, target.mask, target.intrinsics, case.hypotheses, patch_size=5)
    return time.perf_counter() - start


def run() -> dict[str, float]:
    from scipy.spatial import cKDTree  # scipy arrives with scikit-image

    generator = torch.Generator().manual_seed(0)
    depth, mask, k = synthetic_sample()
    cases = stage_cases(generator)

    time_patch(depth, mask, k, cases)  # warm-up
    patch_s = sorted(time_patch(depth, mask, k, cases) for _ in range(3))[1]

    exact_s = kdtree_s = 0.0
    target_errors, near_errors = [], []
    for case in cases:
        rays = backproject(torch.ones_like(case.depth, dtype=torch.float64), case.intrinsics.double())[0]
        valid = case.mask[0]
        points = (rays * case.depth[0].double()).permute(1, 2, 0)[valid]  # (N, 3)
        pixels = valid.nonzero()  # (P, 2)
        planes = case.hypotheses.shape[1]
        order = torch.randperm(len(pixels), generator=generator)

        # Brute force on a subset of pixels (all their planes), scaled to all valid pixels.
        subset = max(1, min(len(pixels), math.ceil(PAIRS_PER_STAGE / (len(points) * planes))))
        chosen = pixels[order[:subset]]
        queries = query_points(case, rays, chosen)
        start = time.perf_counter()
        exact = nearest_distance_bruteforce(queries, points).reshape(planes, -1)
        exact_s += (time.perf_counter() - start) * (len(pixels) / subset)

        # k-d tree: build in full, query a random tenth of the pixels, scale the query time.
        tree_subset = max(1, len(pixels) // KDTREE_FRACTION)
        tree_queries = query_points(case, rays, pixels[order[:tree_subset]]).numpy()
        start = time.perf_counter()
        tree = cKDTree(points.numpy())
        built = time.perf_counter()
        tree.query(tree_queries, k=1, workers=-1)
        kdtree_s += (built - start) + (time.perf_counter() - built) * (len(pixels) / tree_subset)

        patch = sided_distance_patch(case.depth, case.mask, case.intrinsics, case.hypotheses).distance
        patch = patch[0][:, chosen[:, 0], chosen[:, 1]].abs().double()
        scale = 10.0 * case.spacing
        target_errors.append((distance_to_target(patch, scale) - distance_to_target(exact, scale)).abs().flatten())
        near_errors.append((patch - exact)[exact <= case.spacing])

    return {
        "sdf_gt_patch_s": patch_s,
        "sdf_gt_exact_s": exact_s,
        "sdf_gt_speedup": exact_s / patch_s,
        "sdf_gt_exact_kdtree_s": kdtree_s,
        "sdf_gt_kdtree_speedup": kdtree_s / patch_s,
        "sdf_gt_target_err_mean": float(torch.cat(target_errors).mean()),
        "sdf_gt_patch_err_near_mm": float(torch.cat(near_errors).mean()),
    }


def query_points(case: StageCase, rays: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """(D·S, 3) float64 hypothesis points of the S ``pixels`` (S, 2) (row, col), plane-major."""
    depths = case.hypotheses[0][:, pixels[:, 0], pixels[:, 1]].double()  # (D, S)
    pixel_rays = rays[:, pixels[:, 0], pixels[:, 1]].T  # (S, 3)
    return (depths.unsqueeze(-1) * pixel_rays.unsqueeze(0)).reshape(-1, 3)


if __name__ == "__main__":
    print(json.dumps(run(), indent=2, sort_keys=True))
