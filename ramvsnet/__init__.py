"""Region-Aware MVSNet (CVPR 2023) and its CasMVSNet baseline.

The library API (the commands are built on the same modules)::

    import ramvsnet
    predictor = ramvsnet.load("ramvsnet")          # or "casmvsnet", or a .safetensors path
    prediction = predictor.predict(images, intrinsics, extrinsics, (depth_min, depth_max))

    run = ramvsnet.infer("scene", "run", ramvsnet.InferConfig(save_volumes=True))
    ramvsnet.fuse("run"); ramvsnet.mesh("run"); metrics = ramvsnet.evaluate("run").to_dict()

``ramvsnet.write_run`` writes another network's arrays as a run folder for ``view``, ``record`` and ``fuse``.
Names are imported on first use, so ``import ramvsnet`` stays light.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_PIPELINE = ("infer", "fuse", "mesh", "evaluate", "InferConfig", "InferResult", "FuseConfig", "FuseResult",
             "MeshConfig", "MeshResult", "EvalConfig", "EvalResult")

__all__ = ["ForeignStage", "ForeignView", "Prediction", "Predictor", "__version__", "load", "tune_allocator",
           "write_run", *_PIPELINE]

_LAZY = {"load": "ramvsnet.predictor", "Predictor": "ramvsnet.predictor", "Prediction": "ramvsnet.predictor",
         "write_run": "ramvsnet.inference.foreign_run", "ForeignView": "ramvsnet.inference.foreign_run",
         "ForeignStage": "ramvsnet.inference.foreign_run", "tune_allocator": "ramvsnet.runtime",
         **{name: "ramvsnet.pipeline" for name in _PIPELINE}}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
