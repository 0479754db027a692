"""Optional Rerun recording of a training run: losses and volume snapshots on a ``step`` timeline.

Entity paths: ``train/loss/total``, ``train/loss/depth/stage{s}``, ``train/loss/distance/stage{s}``, ``train/lr``,
``train/grad_norm`` (``Scalars``); every ``rerun_volume_every`` steps ``train/volumes/stage{s}/prob`` and
``.../sdf`` (``Tensor``, float16, first sample of the batch, dims D×H×W) and ``train/volumes/stage{s}/depth``
(``DepthImage``). rerun-sdk is imported only when a recording is asked for.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.models.outputs import MVSOutput
from ramvsnet.training.step import StepResult

__all__ = ["RerunTrainingLog"]


class RerunTrainingLog:
    """Writes a ``.rrd`` file while training.

    Args:
        path: the recording file (its folder is created).
    """

    def __init__(self, path: str | Path) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise InputError("--rerun", "", "needs rerun-sdk (pip install 'ramvsnet[workbench]')") from None
        self._rr = rr
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.stream = rr.RecordingStream("ramvsnet-train")
        self.stream.save(str(path))

    def log_step(self, step: int, lr: float, result: StepResult) -> None:
        """Scalars of one optimiser step."""
        rr, rec = self._rr, self.stream
        rec.set_time("step", sequence=step)
        rec.log("train/lr", rr.Scalars(lr))
        if result.skipped:
            rec.log("train/skipped", rr.TextLog(result.reason))
            return
        rec.log("train/loss/total", rr.Scalars(result.loss))
        rec.log("train/grad_norm", rr.Scalars(result.grad_norm))
        for s, value in enumerate(result.depth, start=1):
            rec.log(f"train/loss/depth/stage{s}", rr.Scalars(value))
        for s, value in enumerate(result.distance or [], start=1):
            rec.log(f"train/loss/distance/stage{s}", rr.Scalars(value))

    def log_volumes(self, step: int, output: MVSOutput) -> None:
        """Probability and distance volumes and depth of every stage, first sample of the batch."""
        rr, rec = self._rr, self.stream
        rec.set_time("step", sequence=step)
        for stage in output.stages:
            base = f"train/volumes/stage{stage.stage}"
            prob = stage.prob_volume[0].detach().float().cpu().numpy().astype(np.float16)
            rec.log(f"{base}/prob", rr.Tensor(prob, dim_names=["D", "H", "W"]))
            if stage.distance_volume is not None:
                sdf = stage.distance_volume[0].detach().float().cpu().numpy().astype(np.float16)
                rec.log(f"{base}/sdf", rr.Tensor(sdf, dim_names=["D", "H", "W"]))
            rec.log(f"{base}/depth", rr.DepthImage(stage.depth[0].detach().float().cpu().numpy()))

    def close(self) -> None:
        self.stream.flush()
        self.stream.disconnect()
