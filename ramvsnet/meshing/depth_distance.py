"""The distance volumes a depth map implies on a view's hypotheses: meshing a run's depth maps through the same
integrator as its predicted distances.

For a view's last stage with hypothesis depths d_0 < … < d_{D−1} (spacing Δ per pixel) and its depth map d, the
signed distance along the ray to the depth map's surface at d_i is d − d_i (> 0 in front of it), which is what a
TSDF integrates. Written as the network writes its own, S_i = tanh((d − d_i) / (τ · Δ)), it goes through
:func:`ramvsnet.meshing.distance_integration.integrate_distance_volumes` unchanged: same voxels, same median, same
free-space and behind-the-surface rules, same smoothing after. So ``mesh --distance depth`` is both a mesh for runs
without distance volumes (CasMVSNet) and the control for what RA-MVSNet's S adds over the depth it was fused into:
the two meshes differ only in where each view says the surface is.
"""

from __future__ import annotations

import numpy as np

from ramvsnet.inference.run_folder import MAX_SDF_MAGNITUDE, StageVolumes

__all__ = ["depth_distance_volumes"]


def depth_distance_volumes(stage: StageVolumes, depth: np.ndarray, sdf_scale_planes: float) -> StageVolumes:
    """``stage`` (hypotheses (D, H, W), scene units) with its ``sdf`` replaced by the S that ``depth`` (H, W) implies:
    tanh((depth − d_i) / (τ · Δ)), τ = ``sdf_scale_planes`` spacings, clipped to ±:data:`MAX_SDF_MAGNITUDE` as
    stored volumes are. Pixels without depth (≤ 0) get S = −1 everywhere; the caller masks them out."""
    hypotheses = np.asarray(stage.hypotheses, dtype=np.float64)
    spacing = np.maximum(hypotheses[1] - hypotheses[0], 1e-12)[None]  # D ≥ 2: plan_mesh refuses fewer
    distance = (np.asarray(depth, dtype=np.float64)[None] - hypotheses) / (sdf_scale_planes * spacing)
    sdf = np.clip(np.tanh(distance), -MAX_SDF_MAGNITUDE, MAX_SDF_MAGNITUDE).astype(np.float32)
    return StageVolumes(prob=stage.prob, sdf=sdf, hypotheses=stage.hypotheses)
