"""``TrainingRecorder``: loss curves of a training run as a Rerun recording, on the ``step`` timeline.

The trainer calls::

    with TrainingRecorder(run_dir / "train.rrd") as recorder:
        for step, batch in ...:
            breakdown = mvs_loss(...)
            recorder.log_losses(step, breakdown)          # a LossBreakdown, or any name → float mapping
            recorder.log_scalars(step, {"lr": lr})         # anything else worth a curve

Losses land at ``train/{name}`` (``train/total``, ``train/depth/stage1``, ...; docs/RECORDING.md). The file is
written under a temporary name and renamed onto ``path`` by :meth:`TrainingRecorder.close` (also on leaving the
``with`` block, even after an exception: the curves up to the failure are kept); :meth:`abort` discards it.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import rerun as rr

from ramvsnet.io.atomic import default_file_mode
from workbench.recording import layout
from workbench.recording.blueprint import training_blueprint

__all__ = ["TrainingRecorder", "flatten_losses"]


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


class TrainingRecorder:
    """Writes ``train/{name}`` scalars over the ``step`` timeline to one .rrd file (see the module docstring).

    Args:
        path: the .rrd file to write.
        recording_name: shown in the viewer (default: the file's stem).
    """

    def __init__(self, path: str | Path, recording_name: str | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{self.path.stem}.tmp-", suffix=self.path.suffix,
                                        dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp_name)
        self._rec = rr.RecordingStream(layout.APPLICATION_ID)
        self._rec.save(self._tmp, default_blueprint=training_blueprint())
        self._rec.send_recording_name(recording_name or self.path.stem)
        self._open = True

    def log_scalars(self, step: int, values: Mapping[str, float]) -> None:
        """Log ``train/{name}`` = value at ``step`` for every entry (floats, or 0-d tensors)."""
        if not self._open:
            raise RuntimeError(f"{self.path}: the recorder is closed")
        self._rec.set_time(layout.STEP, sequence=int(step))
        for name, value in values.items():
            self._rec.log(layout.train_scalar(name), rr.Scalars(_scalar(value)))

    def log_losses(self, step: int, losses: Mapping[str, Any] | Any) -> None:
        """Log a loss breakdown (a ``LossBreakdown``-like dataclass or a name → float mapping) at ``step``."""
        self.log_scalars(step, flatten_losses(losses))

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
