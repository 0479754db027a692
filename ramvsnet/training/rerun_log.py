"""The one training recorder: loss curves (and volume snapshots) of a training run as a Rerun recording.

``ramvsnet train --rerun FILE.rrd`` writes it, and so can any training loop::

    with TrainingRecorder(run_dir / "train.rrd") as recorder:
        for step, batch in ...:
            recorder.log_losses(step, breakdown)          # a LossBreakdown, or any name → float mapping
            recorder.log_scalars(step, {"lr": lr})         # anything else worth a curve

Entity paths, all on the ``step`` timeline (docs/RECORDING.md, "Training recordings"):

* ``train/{name}`` (``Scalars``): ``train/total``, ``train/depth/stage{s}``, ``train/distance/stage{s}``,
  ``train/lr``, ``train/grad_norm`` and whatever else is passed to :meth:`TrainingRecorder.log_scalars`;
  ``train/skipped`` (``TextLog``) where a step was skipped, with the reason;
* ``train_volumes/stage{s}/prob`` and ``.../sdf`` (``Tensor``, float16, dims D×H×W, first sample of the batch) and
  ``train_volumes/stage{s}/depth`` (``DepthImage``), every ``rerun_volume_every`` steps.

The stored blueprint plots every ``train/*`` series over ``step`` and, when volumes are recorded, shows each stage's
probability and distance volumes as tensor views beside it. The file is written under a temporary name (named after
this process, :mod:`ramvsnet.io.temp_names`) and renamed onto ``path`` by :meth:`TrainingRecorder.close`, also when
the ``with`` block ends by an exception (the curves up to the failure are kept); :meth:`TrainingRecorder.abort`
discards it. rerun-sdk is imported only when a recording is made.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import default_file_mode
from ramvsnet.io.temp_names import owned_prefix, sweep_stale

if TYPE_CHECKING:
    from ramvsnet.models.outputs import MVSOutput
    from ramvsnet.training.step import StepResult

__all__ = ["APPLICATION_ID", "STEP", "TRAIN", "TRAIN_VOLUMES", "TrainingRecorder", "flatten_losses",
           "training_blueprint"]

#: Rerun application id of every recording this project writes.
APPLICATION_ID = "ramvsnet"
#: The timeline of training recordings.
STEP = "step"
#: Root of the scalar series, and of the volume snapshots.
TRAIN = "train"
TRAIN_VOLUMES = "train_volumes"
#: Stages shown in the blueprint's volume views.
BLUEPRINT_STAGES = 3


def _scalar(value: Any) -> float:
    item = getattr(value, "item", None)  # torch tensors and numpy scalars
    return float(item() if callable(item) else value)


def flatten_losses(losses: Mapping[str, Any] | Any) -> dict[str, float]:
    """Names → floats from a mapping, or from a dataclass such as ``LossBreakdown``.

    Dataclass fields that are sequences become ``{field}/stage{i}`` (i from 1, coarse to fine); fields that are None
    are skipped; tensors become Python floats. ``{"a": 1.0}`` stays ``{"a": 1.0}``.
    """
    if dataclasses.is_dataclass(losses) and not isinstance(losses, type):
        items = {f.name: getattr(losses, f.name) for f in dataclasses.fields(losses)}
    elif isinstance(losses, Mapping):
        items = dict(losses)
    else:
        raise TypeError(f"losses must be a mapping or a dataclass, got {type(losses).__name__}")
    flat: dict[str, float] = {}
    for name, value in items.items():
        if value is None:
            continue
        if isinstance(value, (tuple, list)):
            for index, part in enumerate(value, start=1):
                flat[f"{name}/stage{index}"] = _scalar(part)
        else:
            flat[str(name)] = _scalar(value)
    return flat


def training_blueprint(volumes: bool = False) -> Any:
    """The stored blueprint: every ``train/*`` series in one plot over ``step``; with ``volumes`` also a tab per
    stage with its probability and distance tensors."""
    import rerun.blueprint as rrb

    curves = rrb.TimeSeriesView(origin=TRAIN, name="losses")
    if not volumes:
        body: Any = curves
    else:
        tabs = [rrb.Horizontal(rrb.TensorView(origin=f"{TRAIN_VOLUMES}/stage{s}/prob", name=f"P stage {s}"),
                               rrb.TensorView(origin=f"{TRAIN_VOLUMES}/stage{s}/sdf", name=f"S stage {s}"),
                               name=f"stage {s}")
                for s in range(1, BLUEPRINT_STAGES + 1)]
        body = rrb.Horizontal(curves, rrb.Tabs(*tabs), column_shares=[1, 1])
    return rrb.Blueprint(body, rrb.TimePanel(timeline=STEP), collapse_panels=False)


class TrainingRecorder:
    """Writes a training run's curves (and volume snapshots) to one .rrd file (see the module docstring).

    Args:
        path: the .rrd file to write (its folder is created).
        recording_name: shown in the viewer (default: the file's stem).
        volumes: volume snapshots will be logged (adds their views to the blueprint).
        option: the option to blame when rerun-sdk is missing.
    """

    def __init__(self, path: str | Path, recording_name: str | None = None, volumes: bool = False,
                 option: str = "--rerun") -> None:
        try:
            import rerun as rr
        except ImportError:
            raise InputError(option, "", "needs rerun-sdk (pip install 'ramvsnet[workbench]')") from None
        self._rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        prefix = f".{self.path.stem}.tmp-"
        sweep_stale(self.path.parent, prefix, self.path.suffix)
        fd, tmp_name = tempfile.mkstemp(prefix=owned_prefix(prefix), suffix=self.path.suffix, dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp_name)
        self._rec = rr.RecordingStream(APPLICATION_ID)
        self._rec.save(self._tmp, default_blueprint=training_blueprint(volumes))
        self._rec.send_recording_name(recording_name or self.path.stem)
        self._open = True

    def _at(self, step: int) -> Any:
        if not self._open:
            raise RuntimeError(f"{self.path}: the recorder is closed")
        self._rec.set_time(STEP, sequence=int(step))
        return self._rec

    def log_scalars(self, step: int, values: Mapping[str, float]) -> None:
        """Log ``train/{name}`` = value at ``step`` for every entry (floats, or 0-d tensors)."""
        rec = self._at(step)
        for name, value in values.items():
            rec.log(f"{TRAIN}/{name}", self._rr.Scalars(_scalar(value)))

    def log_losses(self, step: int, losses: Mapping[str, Any] | Any) -> None:
        """Log a loss breakdown (a ``LossBreakdown``-like dataclass or a name → float mapping) at ``step``."""
        self.log_scalars(step, flatten_losses(losses))

    def log_step(self, step: int, lr: float, result: StepResult) -> None:
        """One optimiser step of ``ramvsnet train``: its losses, learning rate and gradient norm (or why it was
        skipped)."""
        values: dict[str, float] = {"lr": lr}
        if result.skipped:
            self.log_scalars(step, values)
            self._at(step).log(f"{TRAIN}/skipped", self._rr.TextLog(result.reason))
            return
        values.update({"total": result.loss, "grad_norm": result.grad_norm})
        values.update(flatten_losses({"depth": list(result.depth), "distance": list(result.distance or [])}))
        self.log_scalars(step, values)

    def log_volumes(self, step: int, output: MVSOutput) -> None:
        """Probability and distance volumes and depth of every stage, first sample of the batch."""
        rr, rec = self._rr, self._at(step)
        for stage in output.stages:
            base = f"{TRAIN_VOLUMES}/stage{stage.stage}"
            prob = stage.prob_volume[0].detach().float().cpu().numpy().astype(np.float16)
            rec.log(f"{base}/prob", rr.Tensor(prob, dim_names=["D", "H", "W"]))
            if stage.distance_volume is not None:
                sdf = stage.distance_volume[0].detach().float().cpu().numpy().astype(np.float16)
                rec.log(f"{base}/sdf", rr.Tensor(sdf, dim_names=["D", "H", "W"], value_range=(-1.0, 1.0)))
            rec.log(f"{base}/depth", rr.DepthImage(stage.depth[0].detach().float().cpu().numpy()))

    def close(self) -> Path:
        """Finish the file and rename it onto :attr:`path`; returns the path. Closing twice is harmless."""
        if self._open:
            self._open = False
            try:
                self._rec.flush()
            finally:
                self._rec.disconnect()
            os.chmod(self._tmp, default_file_mode())  # mkstemp made it 0600
            os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Stop recording and delete the temporary file; :attr:`path` is left as it was."""
        if self._open:
            self._open = False
            self._rec.disconnect()
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> TrainingRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
