"""The pipeline steps as a library: one function per step, a frozen dataclass config in and a dataclass result out.

    from ramvsnet.pipeline import EvalConfig, FuseConfig, InferConfig, MeshConfig, evaluate, fuse, infer, mesh

    infer(scene, run, InferConfig(save_volumes=True))   # the run folder (docs/ARCHITECTURE.md, "Pipeline API")
    fuse(run, FuseConfig(min_views=2))                  # RUN/points.ply
    mesh(run, MeshConfig())                             # RUN/mesh.ply and RUN/mesh_tsdf.ply
    evaluate(run, EvalConfig(thetas=(0.1, 1.0)))        # RUN/metrics.json; .to_dict() is the command's JSON

The ``ramvsnet infer|fuse|mesh|eval`` commands parse their options into these configs, call these functions and
print the results. A config refuses an impossible value when it is built, with :class:`ramvsnet.errors.InputError`
naming the command-line option (``--voxel: must be ...``). The step modules import their heavy dependencies (torch,
open3d, trimesh) on first call, so importing this package stays light.
"""

from __future__ import annotations

from ramvsnet.pipeline.eval_step import EvalConfig, EvalResult, ThetaRow, evaluate
from ramvsnet.pipeline.fuse_step import FuseConfig, FuseResult, fuse
from ramvsnet.pipeline.infer_step import InferConfig, InferResult, infer
from ramvsnet.pipeline.mesh_step import MeshConfig, MeshResult, mesh

__all__ = ["EvalConfig", "EvalResult", "FuseConfig", "FuseResult", "InferConfig", "InferResult", "MeshConfig",
           "MeshResult", "ThetaRow", "evaluate", "fuse", "infer", "mesh"]
